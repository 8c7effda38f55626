"""Where an offline identification spends its time: ``make profile BAG=... [ARGS=...]``.

Runs ``fayet_identify BAG ARGS --json`` in this process under cProfile and prints the
functions that take the most time, by their own time and with what they call, and how long
the imports took (``python -X importtime`` in a child process, the slowest modules).
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import pstats
import re
import subprocess
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('bag')
    p.add_argument('args', nargs=argparse.REMAINDER, help='more options of fayet_identify')
    p.add_argument('--top', type=int, default=25, help='rows of each table (default 25)')
    ns = p.parse_args(argv)
    argv_identify = [ns.bag, *ns.args, '--json']

    # the whole run's imports: fayet_identify loads the pipeline only after parsing
    run = (
        'import sys\nfrom fayet_ros.console import identify\n'
        'sys.argv = ["fayet_identify", *sys.argv[1:]]\nsys.exit(identify())'
    )
    imports = subprocess.run(
        [sys.executable, '-X', 'importtime', '-c', run, *argv_identify],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    rows, total = [], 0
    for line in imports.stderr.splitlines():
        m = re.match(r'import time:\s+(\d+) \|\s+(\d+) \|(\s*)(\S+)', line)
        if m:
            rows.append((int(m[2]), int(m[1]), m[4]))
            total += int(m[2]) if len(m[3]) == 1 else 0  # a top-level import
    print(
        f'# imports of fayet_identify {" ".join(argv_identify)}: {total / 1e3:.0f} ms; '
        'slowest, cumulative and self ms'
    )
    for cumulative, own, name in sorted(rows, reverse=True)[: ns.top]:
        print(f'{cumulative / 1e3:8.1f} {own / 1e3:8.1f}  {name}')

    from fayet_ros.console import single_threaded_blas

    single_threaded_blas()  # as the console script runs: before numpy loads
    from fayet_ros.cli.identify import identify_main

    profile = cProfile.Profile()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        profile.enable()
        status = identify_main(argv_identify)
        profile.disable()
    stats = pstats.Stats(profile)
    print(f'\n# fayet_identify {" ".join(argv_identify)}: exit {status}, by own time')
    stats.sort_stats('tottime').print_stats(ns.top)
    print('# by cumulative time')
    stats.sort_stats('cumulative').print_stats(ns.top)
    return 0


if __name__ == '__main__':
    sys.exit(main())
