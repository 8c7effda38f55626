"""The JSON `fayet_identify` prints for every bundled bag, saved and compared, to check that a
refactoring changes no result.

Usage:
    python scripts/json_snapshot.py save FILE              # this checkout's outputs into FILE
    python scripts/json_snapshot.py compare FILE [--rtol R] [--only KEYS]

Each case runs the installed console script (whatever the package's layout) on one bag of
`bags/` with the options that bag needs. ``compare`` walks both JSON trees: strings, booleans,
keys and lengths must be equal, numbers equal to ``R`` relative to the largest magnitude of
their array (default 1e-12); it prints every difference and exits 1 if there is one. The
figures depend on the CPU's rounding, so the snapshot is kept out of the repository.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
import json
from pathlib import Path
import shutil
import subprocess
import sys
from typing import Any

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'

#: bag -> the options it needs, and a few variants that exercise other paths
CASES: dict[str, tuple[str, ...]] = {
    'payload_clean': (),
    'payload_noisy': (),
    'payload_noisy --segments': ('--segments',),
    'payload_noisy --bias zero': ('--bias', 'zero'),
    'payload_noisy --time-offset 0': ('--time-offset', '0'),
    'payload_noisy --bounding-box': ('--bounding-box', *'-0.2 -0.2 -0.1 0.2 0.2 0.3'.split()),
    'payload_damaged': (),
    'payload_world_noisy': ('--wrench-frame', 'world'),
    'paper_1N': ('--cutoff', '0'),
    'paper_3N': ('--cutoff', '0'),
    'paper_5N': ('--cutoff', '0'),
    'arm_noisy': ('--joint-states', '/joint_states'),
    'arm_noisy tool0': ('--joint-states', '/joint_states', '--body-frame', 'tool0'),
}


def run_case(name: str) -> dict[str, Any]:
    exe = shutil.which('fayet_identify', path=str(Path(sys.executable).parent))
    if exe is None:
        raise SystemExit('error: fayet_identify is not installed beside this Python')
    bag = BAGS / name.split()[0]
    proc = subprocess.run(
        [exe, str(bag), '--json', *CASES[name]], capture_output=True, text=True, cwd=REPO
    )
    if not proc.stdout.strip():
        raise SystemExit(f'error: {name}: no JSON (exit {proc.returncode}): {proc.stderr}')
    out = json.loads(proc.stdout)
    out['_exit'] = proc.returncode
    return out


def differences(a: Any, b: Any, rtol: float, where: str = '') -> Iterator[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                yield f'{where}.{key}: only in {"the snapshot" if key in a else "this run"}'
            else:
                yield from differences(a[key], b[key], rtol, f'{where}.{key}')
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            yield f'{where}: length {len(a)} != {len(b)}'
            return
        scale = max([abs(x) for x in _numbers(a)] + [0.0])
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if _is_number(x) and _is_number(y):
                if abs(x - y) > rtol * max(scale, abs(x), abs(y)):
                    yield f'{where}[{i}]: {x!r} != {y!r}'
            else:
                yield from differences(x, y, rtol, f'{where}[{i}]')
    elif _is_number(a) and _is_number(b):
        if abs(a - b) > rtol * max(abs(a), abs(b)):
            yield f'{where}: {a!r} != {b!r}'
    elif a != b:
        yield f'{where}: {a!r} != {b!r}'


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _numbers(values: list[Any]) -> Iterator[float]:
    for x in values:
        if _is_number(x):
            yield float(x)
        elif isinstance(x, list):
            yield from _numbers(x)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('action', choices=['save', 'compare'])
    p.add_argument('file', type=Path)
    p.add_argument('--rtol', type=float, default=1e-12)
    p.add_argument('--only', nargs='*', help='compare only these top-level keys')
    args = p.parse_args(argv)
    outputs = {name: run_case(name) for name in CASES}
    if args.action == 'save':
        args.file.write_text(json.dumps(outputs, indent=1, sort_keys=True))
        print(f'{len(outputs)} cases saved to {args.file}')
        return 0
    saved = json.loads(args.file.read_text())
    found = 0
    for name, out in outputs.items():
        ref = saved.get(name)
        if ref is None:
            print(f'{name}: not in the snapshot')
            continue
        if args.only:
            ref = {k: ref[k] for k in args.only if k in ref}
            out = {k: out[k] for k in args.only if k in out}
        diffs = list(differences(ref, out, args.rtol, name))
        found += len(diffs)
        print(f'{name}: ' + ('equal' if not diffs else f'{len(diffs)} differences'))
        for line in diffs[:40]:
            print(f'  {line}')
    return 1 if found else 0


if __name__ == '__main__':
    sys.exit(main())
