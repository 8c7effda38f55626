"""`make bench`: speed and memory of the offline path (and of the node, bench_node.py, of
large meshes as priors, bench_meshes.py, of the fleet, bench_fleet.py, and last the speed
targets side by side, bench_targets.py).

Prints figures; asserts nothing (the targets are stated beside the figures).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
BAG30 = REPO / 'bags' / 'payload_noisy'


def timed(cmd: list[str]) -> tuple[float, float, str]:
    # fork + exec + wait4: the rusage (peak RSS) of this one child, as /usr/bin/time gives
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        out_fd = os.open(str(OUT), os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(out_fd, 1)
        os.execv(cmd[0], cmd)
    _, status, usage = os.wait4(pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f'error: {" ".join(cmd)} failed')
    return wall, usage.ru_maxrss / 1024, OUT.read_text()


OUT = Path(tempfile.gettempdir()) / f'fayet_bench_out_{os.getpid()}.txt'  # one per run


def main() -> int:
    identify = [str(BIN / 'fayet_identify')]
    plain = [sys.executable, str(REPO / 'bench' / 'plain_identify.py')]
    print(f'# offline identification of {BAG30.name} (30 s: 6 000 poses + 30 000 wrenches)')
    ours, base = [], []
    for _ in range(7):  # interleaved, so both see the same machine load
        ours.append(timed([*identify, str(BAG30), '--json'])[0])
        base.append(timed([*plain, str(BAG30)])[0])
    m_ours, m_base = statistics.median(ours), statistics.median(base)
    print(f'fayet_identify --json   median {m_ours:.3f} s  (min {min(ours):.3f})')
    print(f'plain rosbags + numpy   median {m_base:.3f} s  (min {min(base):.3f})')
    print(f'speed-up end to end     {m_base / m_ours:.2f}x   (target >= 4x)')
    _, _, out = timed([*identify, str(BAG30), '--json'])
    res = json.loads(out)
    e = res['error']
    print(
        f'accuracy (ours)         mass {100 * e["mass_rel"]:.4f} %, '
        f'com {1e3 * e["com_m"]:.4f} mm, inertia {100 * e["inertia_rel"]:.3f} %'
    )
    print(f'(plain)                 {timed([*plain, str(BAG30)])[2].strip()}')
    t_import = statistics.median(
        timed([sys.executable, '-c', 'import numpy, rosbags.rosbag2'])[0] for _ in range(5)
    )
    print(f'of which start-up       {t_import:.3f} s (python + numpy + rosbags imports)')
    t_help = [timed([*identify, '--help'])[0] for _ in range(9)]
    print(
        f'fayet_identify --help   {statistics.median(t_help):.3f} s median of 9, min '
        f'{min(t_help):.3f} s (no numpy: test_architecture)'
    )

    print('\n# peak memory against recording length')
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for seconds in (30, 300):
            path = Path(tmp) / f'payload_{seconds}s'
            subprocess.run(
                [str(BIN / 'fayet_simulate'), str(path), '--noisy', '--duration', str(seconds)],
                check=True,
                capture_output=True,
            )
            size = sum(f.stat().st_size for f in path.iterdir()) / 1e6
            wall, rss, out = timed([*identify, str(path), '--json'])
            rows.append((seconds, size, wall, rss, json.loads(out)['samples']))
        for seconds, size, wall, rss, samples in rows:
            print(
                f'{seconds:4d} s of data  {size:6.1f} MB bag  {samples:6d} samples  '
                f'{wall:6.2f} s  peak RSS {rss:6.1f} MB'
            )
        print(
            f'peak RSS ratio 300 s / 30 s: {rows[1][3] / rows[0][3]:.2f} '
            '(1.0 = independent of length)'
        )

    print('\n# the numeric core (bench/bench_core.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_core.py')], check=False)
    print('\n# the compensated wrench and contact screening (bench/bench_contact.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_contact.py')], check=False)
    print('\n# priors on light and multi-material tools (bench/bench_priors.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_priors.py')], check=False)
    print('\n# large meshes as --prior and --shape (bench/bench_meshes.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_meshes.py')], check=False)

    node_bench = REPO / 'bench' / 'bench_node.py'
    if node_bench.exists():
        print('\n# live node (bench/bench_node.py)', flush=True)
        subprocess.run([sys.executable, str(node_bench)], check=False)
    print("\n# fayet_play's pacing (bench/bench_play.py)", flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_play.py')], check=False)
    print('\n# live node with poses from joint states (bench/bench_node_robot.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_node_robot.py')], check=False)
    fleet_bench = REPO / 'bench' / 'bench_fleet.py'
    if fleet_bench.exists():
        print('\n# fleet (bench/bench_fleet.py)', flush=True)
        subprocess.run([sys.executable, str(fleet_bench)], check=False)
    print('\n# the speed targets side by side (bench/bench_targets.py)', flush=True)
    subprocess.run([sys.executable, str(REPO / 'bench' / 'bench_targets.py')], check=False)
    return 0


if __name__ == '__main__':
    sys.exit(main())
