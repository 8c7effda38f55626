"""The README's table of measured accuracy on the bundled bags, re-measured: `make accuracy`.

Runs the installed `fayet_identify` on each bag of `bags/` twice, with the sensor offset and
the clock offset not estimated (`--bias zero --time-offset 0`: the simulated sensor is zeroed
and on time) and with the defaults, and prints the table's rows as Markdown.
`test/test_readme.py` checks the README's rows against these figures.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Any

import numpy as np

from fayet_ros.core.inertia import pseudo_inertia

REPO = Path(__file__).resolve().parent.parent
FIXED = ('--bias', 'zero', '--time-offset', '0')

#: bag -> (its options, the row's bar)
PAYLOADS = {
    'payload_clean': ((), '0.05 %, 0.2 mm, 0.5 %'),
    'payload_noisy': ((), '0.1 %, 0.5 mm, 1 %'),
    'payload_world_noisy': (('--wrench-frame', 'world'), 'same'),
    'payload_damaged': ((), '0.2 %, 1 mm, 2 %'),
}
PAPER = [f'paper_{k}N' for k in range(1, 6)]


def identify(bag: str, *options: str, allowed: tuple[int, ...] = (0,)) -> dict[str, Any]:
    exe = shutil.which('fayet_identify', path=str(Path(sys.executable).parent))
    if exe is None:
        raise SystemExit('error: fayet_identify is not installed beside this Python')
    proc = subprocess.run(
        [exe, str(REPO / 'bags' / bag), '--json', *options], capture_output=True, text=True
    )
    if proc.returncode not in allowed:
        raise SystemExit(f'error: {bag}: exit {proc.returncode}: {proc.stderr.strip()}')
    out: dict[str, Any] = json.loads(proc.stdout)
    return out


@dataclass(frozen=True)
class Errors:
    """Errors against the bag's ground truth: mass [%], COM [mm], inertia (Frobenius) [%]."""

    mass: float
    com: float
    inertia: float

    @classmethod
    def of(cls, out: dict[str, Any]) -> Errors:
        e = out['error']
        return cls(100 * e['mass_rel'], 1000 * e['com_m'], 100 * e['inertia_rel'])

    def cells(self) -> list[str]:
        return [f'{self.mass:.2g} %', f'{self.com:.2g} mm', f'{self.inertia:.3g} %']


@dataclass(frozen=True)
class PayloadRow:
    bag: str
    fixed: Errors
    defaults: Errors
    rejected: int
    missing: int
    jumps: int


def payload_row(bag: str) -> PayloadRow:
    options, _ = PAYLOADS[bag]
    fixed = identify(bag, *options, *FIXED)
    defaults = identify(bag, *options)
    missing = sum(g['missing'] for g in fixed['gaps'].values())
    jumps = fixed['events'].get('time_jump_back', 0)
    return PayloadRow(
        bag, Errors.of(fixed), Errors.of(defaults), fixed['rejected'], missing, jumps
    )


def paper_error(bag: str) -> float:
    """Largest absolute error of H on a paper bag (noise-free: no filter)."""
    # 2 s of data: too few blocks for an uncertainty, so exit 3 (not identified) is expected
    out = identify(bag, '--cutoff', '0', allowed=(0, 3))
    t = out['truth']
    truth = pseudo_inertia(t['mass'], t['com'], t['inertia'])
    return float(np.max(np.abs(np.asarray(out['pseudo_inertia']) - truth)))


def payload_label(row: PayloadRow) -> str:
    label = f'`{row.bag}`'
    if row.bag == 'payload_world_noisy':
        return f'{label} (sqlite3, `--wrench-frame world`)'
    if row.rejected:
        label += (
            f' ({row.rejected} messages rejected by cause, of them {row.missing} missing in'
            f' its two dropouts; {row.jumps} jump back)'
        )
    return label


def markdown(rows: list[PayloadRow], paper: list[float]) -> str:
    lines = [
        '| bag | mass | COM | inertia (Frobenius, rel.) | with the defaults: mass, COM, '
        'inertia | bar |',
        '|---|---|---|---|---|---|',
    ]
    for row in rows:
        cells = [payload_label(row), *row.fixed.cells(), ', '.join(row.defaults.cells())]
        lines.append('| ' + ' | '.join([*cells, PAYLOADS[row.bag][1]]) + ' |')
    lines.append(
        f'| `paper_1N` … `paper_5N` (`--cutoff 0`) | max abs. error of H: '
        f'{min(paper):.2g} … {max(paper):.2g} | | | | 1e-4 |'
    )
    return '\n'.join(lines)


def measure() -> tuple[list[PayloadRow], list[float]]:
    return [payload_row(bag) for bag in PAYLOADS], [paper_error(bag) for bag in PAPER]


def main() -> int:
    print(markdown(*measure()))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
