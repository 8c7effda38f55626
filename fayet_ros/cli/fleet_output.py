"""A fleet's rows written out: JSON, CSV and Parquet tables (one column per vector or matrix
entry), whole or not at all, and the table printed without ``--out``."""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import csv
import json
import math
import os
from typing import Any

import numpy as np

from fayet_ros.cli.fleet_merge import PAYLOAD_FIELDS, FleetResult
from fayet_ros.cli.fleet_task import BAG_FIELDS, SALVAGED_FIELDS
from fayet_ros.cli.options import CliError
from fayet_ros.pipeline.estimate import PARTS
from fayet_ros.report.table import format_vector

__all__ = ['flat_columns', 'flat_row', 'write_output', 'fleet_table']


OUTPUT_SUFFIXES = ('.json', '.csv', '.parquet')


_AXES = 'xyz'
_IU3 = [(i, j) for i in range(3) for j in range(i, 3)]
_IU4 = [(i, j) for i in range(4) for j in range(i, 4)]


def flat_columns(kind: str) -> list[tuple[str, str]]:
    """(name, type) of the columns of the CSV and Parquet tables of ``kind`` 'bags' or
    'payloads': vectors and matrices in one column per entry (``com_x``, ``ixy`` for the
    inertia about the COM, ``h14`` for the pseudo-inertia H, upper triangles), ``std_*``
    and ``identified_*`` likewise; types 'str', 'float', 'int', 'bool' and 'list' (of bag
    paths: a list of strings in Parquet, a JSON list in CSV)."""
    fields_ = BAG_FIELDS if kind == 'bags' else PAYLOAD_FIELDS
    types = {
        'samples': 'int', 'rejected': 'int', 'messages': 'int', 'bags': 'int', 'failed': 'int',
        'bag': 'str', 'payload': 'str', 'status': 'str', 'error': 'str', 'fit_ok': 'bool',
        'merged': 'list', 'left_out': 'list',
    }  # fmt: skip
    cols: list[tuple[str, str]] = []
    for name in fields_:
        if name == 'identified':
            cols += [(f'identified_{part}', 'bool') for part in PARTS]
        elif name == 'com':
            cols += [(f'com_{a}', 'float') for a in _AXES]
        elif name == 'inertia':
            cols += [(f'i{_AXES[i]}{_AXES[j]}', 'float') for i, j in _IU3]
        elif name == 'pseudo_inertia':
            cols += [(f'h{i + 1}{j + 1}', 'float') for i, j in _IU4]
        elif name == 'salvaged':
            cols += [(f'salvaged_{k}', 'str' if k == 'reason' else 'int') for k in SALVAGED_FIELDS]
        elif name == 'std':
            cols += [('std_mass', 'float')]
            cols += [(f'std_com_{a}', 'float') for a in _AXES]
            cols += [(f'std_i{_AXES[i]}{_AXES[j]}', 'float') for i, j in _IU3]
        else:
            cols.append((name, types.get(name, 'float')))
    return cols


def flat_row(row: dict[str, Any]) -> dict[str, Any]:
    """A row with one value per column of :func:`flat_columns` (None where unknown)."""
    out: dict[str, Any] = {}
    for name, value in row.items():
        if name == 'identified':
            out.update({f'identified_{part}': (value or {}).get(part) for part in PARTS})
        elif name == 'com':
            out.update({f'com_{a}': value and value[k] for k, a in enumerate(_AXES)})
        elif name == 'inertia':
            out.update({f'i{_AXES[i]}{_AXES[j]}': value and value[i][j] for i, j in _IU3})
        elif name == 'pseudo_inertia':
            out.update({f'h{i + 1}{j + 1}': value and value[i][j] for i, j in _IU4})
        elif name == 'salvaged':
            out.update({f'salvaged_{k}': (value or {}).get(k) for k in SALVAGED_FIELDS})
        elif name == 'std':
            std = value or {}
            com, inertia = std.get('com'), std.get('inertia')
            out['std_mass'] = std.get('mass')
            out.update({f'std_com_{a}': com and com[k] for k, a in enumerate(_AXES)})
            out.update({f'std_i{_AXES[i]}{_AXES[j]}': inertia and inertia[i][j] for i, j in _IU3})
        else:
            out[name] = value
    return out


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def output_paths(out: str) -> list[str]:
    """The files ``--out`` writes: itself for .json, ``NAME-bags`` and ``NAME-payloads``
    with its suffix for .csv and .parquet."""
    stem, suffix = os.path.splitext(out)
    if suffix == '.json':
        return [out]
    return [f'{stem}-bags{suffix}', f'{stem}-payloads{suffix}']


def _write_csv(path: str, kind: str, rows: list[dict[str, Any]]) -> None:
    names = [name for name, _ in flat_columns(kind)]
    with open(path, 'w', newline='', encoding='utf-8') as f:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_cell(v) for k, v in flat_row(row).items()})


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ''
    return json.dumps(value) if isinstance(value, list) else value


def _write_parquet(path: str, kind: str, rows: list[dict[str, Any]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrow = {
        'str': pa.string(), 'float': pa.float64(), 'int': pa.int64(), 'bool': pa.bool_(),
        'list': pa.list_(pa.string()),
    }  # fmt: skip
    schema = pa.schema([(name, arrow[t]) for name, t in flat_columns(kind)])
    flat = [flat_row(row) for row in rows]
    table = pa.Table.from_pylist(flat, schema=schema)
    pq.write_table(table, path)


def write_output(out: str, result: FleetResult) -> list[str]:
    """Write the rows to ``out`` (.json, .csv or .parquet; :func:`output_paths`) whole or not
    at all: each file is written beside its place and renamed over it once all are written.
    Returns the paths written."""
    suffix = os.path.splitext(out)[1]
    if suffix not in OUTPUT_SUFFIXES:
        raise CliError(f'--out must end in {", ".join(OUTPUT_SUFFIXES)}, got {out!r}')
    paths = output_paths(out)
    temps = [f'{os.path.dirname(os.path.abspath(p))}/.{os.path.basename(p)}.part' for p in paths]
    try:
        if suffix == '.json':
            doc = _json_safe({'bags': result.bags, 'payloads': result.payloads})
            with open(temps[0], 'w', encoding='utf-8') as f:
                json.dump(doc, f, indent=1, allow_nan=False)
                f.write('\n')
        else:
            write = _write_csv if suffix == '.csv' else _write_parquet
            write(temps[0], 'bags', result.bags)
            write(temps[1], 'payloads', result.payloads)
        for tmp, path in zip(temps, paths, strict=True):
            os.replace(tmp, path)
    finally:
        for tmp in temps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return paths


def _cell(value: Any, fmt: str) -> str:
    return '-'.rjust(len(format(0, fmt))) if value is None else format(value, fmt)


def _vec(v: Sequence[float] | None, scale: float, digits: int) -> str:
    return '-' if v is None else format_vector(v, f'+.{digits}f', scale=scale)


def _moments(inertia: list[list[float]] | None) -> list[float] | None:
    return None if inertia is None else np.linalg.eigvalsh(np.array(inertia)).tolist()


def _salvage_note(row: dict[str, Any]) -> str:
    s = row.get('salvaged')
    return f'salvaged ({s["reason"]}): {s["messages"]} messages read' if s else ''


def fleet_table(result: FleetResult) -> str:
    """The table ``fayet_fleet`` prints without ``--out``: payloads, then bags."""
    n_err = len(result.bags) - result.ok - result.misfits
    lines = [
        f'{len(result.bags)} bags ({result.ok} ok, {result.misfits} misfits, {n_err} errors), '
        f'{len(result.payloads)} payloads',
        '',
        f'{"payload":24s} {"bags":>5s} {"samples":>8s} {"mass [kg]":>10s} {"± std":>9s} '
        f'{"com [mm]":>28s} {"principal moments [kg m2]":>32s}',
    ]
    for row in result.payloads:
        std = row['std'] or {}
        lines.append(
            f'{row["payload"]:24s} {row["bags"]:5d} {_cell(row["samples"], "8d")} '
            f'{_cell(row["mass"], "10.5f")} {_cell(std.get("mass"), "9.1e")} '
            f'{_vec(row["com"], 1e3, 3):>28s} {_vec(_moments(row["inertia"]), 1.0, 6):>32s}'
            + (f'  {row["status"]}: {row["error"]}' if row['error'] else '')
            + (f'  left out: {", ".join(row["left_out"])}' if row['left_out'] else '')
        )
    lines += [
        '',
        f'{"bag":40s} {"status":6s} {"mass [kg]":>10s} {"samples":>8s} {"duration [s]":>12s} '
        f'{"rejected":>8s}  error',
    ]
    for row in result.bags:
        lines.append(
            f'{row["bag"]:40s} {row["status"]:6s} {_cell(row["mass"], "10.5f")} '
            f'{_cell(row["samples"], "8d")} {_cell(row["duration"], "12.2f")} '
            f'{_cell(row["rejected"], "8d")}  {row["error"] or _salvage_note(row)}'.rstrip()
        )
    return '\n'.join(lines)
