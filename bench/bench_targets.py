"""The targets of the speed issue, measured side by side in one run on this machine.

Each row of the issue's table (docs: issue "Fast again"), with the plain rosbags + numpy
script (bench/plain_identify.py) as the baseline where there is one:

1. offline, a 30 s sqlite3 bag (6 000 poses + 30 000 wrenches, noisy): ``fayet_identify BAG
   --json`` against the plain script, interleaved, median wall time of 5 runs each
2. offline, a 10-minute mcap bag (120 000 poses + 600 000 wrenches): the same (2 runs each),
   and fayet_identify's peak RSS (fork + wait4, bench/run.py ``timed``)
3. fayet_node fed by fayet_play at 1x, 30 s of 7 kHz wrench + 1 kHz pose: node CPU (utime +
   stime over the playback; 100 % = one core), messages lost (sent by the player less
   received in the node's diagnostics)
4. fayet_node, robot stack (``pose_source:=joint_states``): the 40 s noisy arm recording,
   1 kHz wrench + 500 Hz joint states + its URDF, at 1x: node CPU
5. the real node's window solve with a bounding box: the 9 g ruler of sim.TOOLS (its
   axis-aligned box as ``bounding_box``), 20 s at 1x, ``window:=0.5``: solve time per window
   from the diagnostics, median and max
6. ``~/contact_wrench`` to a best-effort subscriber at 2x on a noisy 30 s payload recording
   with three 5-15 N pushes: input wrench stamps that arrive as contact wrenches, one message
   per input (the node's count against the player's), and the lag from an input wrench's
   publication (its due time in fayet_play's pacing, dated by the input poses' arrivals) to
   its contact wrench's arrival

    python bench/bench_targets.py        (make bench-targets)

Prints the machine and the table; asserts nothing (a row that fails says so and the rest
run). Every rclpy process runs with DDS on localhost only, in a namespace of its own.
"""

from __future__ import annotations

import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'bench'))

import bench_node  # noqa: E402
import numpy as np  # noqa: E402
from run import timed  # noqa: E402

BIN = Path(sys.executable).parent
IDENTIFY = [str(BIN / 'fayet_identify')]
PLAIN = [sys.executable, str(REPO / 'bench' / 'plain_identify.py')]
NS = 1_000_000_000

Row = tuple[str, str, str, str, str, str]  # row, measured, baseline, target, met, issue's today


def simulate(out: Path, *args: str) -> Path:
    subprocess.run(
        [str(BIN / 'fayet_simulate'), str(out), *args],
        check=True,
        capture_output=True,
        env=bench_node.env(),
    )
    return out


def met(ok: bool) -> str:
    return 'yes' if ok else 'no'


def offline(bag: Path, runs: int) -> tuple[list[float], list[float], list[float]]:
    """Interleaved wall times (ours, plain) and our peak RSS [MB]."""
    ours, plain, rss = [], [], []
    for _ in range(runs):  # interleaved: both see the same load
        wall, peak, _ = timed([*IDENTIFY, str(bag), '--json'])
        ours.append(wall)
        rss.append(peak)
        plain.append(timed([*PLAIN, str(bag)])[0])
    return ours, plain, rss


def row_30s(tmp: Path) -> list[Row]:
    bag = simulate(tmp / 'payload_30s_sqlite3', '--noisy', '--storage', 'sqlite3')
    ours, plain, _ = offline(bag, 5)
    a, b = statistics.median(ours), statistics.median(plain)
    return [
        (
            '1 offline 30 s sqlite3 (36 k msgs)',
            f'{a:.3f} s ({b / a:.2f}x)',
            f'{b:.3f} s',
            '>= 4x',
            met(b / a >= 4),
            '1.8-2.8x',
        )
    ]


def row_600s(tmp: Path) -> list[Row]:
    bag = simulate(tmp / 'payload_600s_mcap', '--noisy', '--duration', '600', '--storage', 'mcap')
    ours, plain, rss = offline(bag, 2)
    a, b = statistics.median(ours), statistics.median(plain)
    return [
        (
            '2 offline 10 min mcap (720 k msgs)',
            f'{a:.2f} s ({b / a:.2f}x)',
            f'{b:.2f} s',
            '>= 10x',
            met(b / a >= 10),
            '4.1x (3.1 s vs 12.9 s)',
        ),
        ('2 ... peak RSS of fayet_identify', f'{max(rss):.0f} MB', '-', '<= 150 MB',
         met(max(rss) <= 150), '-'),
    ]  # fmt: skip


def lost(r: dict[str, Any], sent_topics: tuple[str, ...]) -> int:
    sent = sum(r['sent_by_topic'].get(t, 0) for t in sent_topics)
    return sent - sum(r['received'])


def row_node(tmp: Path) -> list[Row]:
    bag = simulate(
        tmp / 'payload_7k', '--noisy', '--duration', '30', '--pose-rate', '1000',
        '--wrench-rate', '7000',
    )  # fmt: skip
    r = bench_node.run(bag, rate=1.0, seconds=30.0, ns=f'/targets_{os.getpid()}_node')
    n_lost = lost(r, ('/pose', '/wrench'))
    sent = r['sent_by_topic']
    return [
        (
            '3 node 7 kHz wrench + 1 kHz pose, 1x',
            f'{r["cpu"]:.1f} % CPU, {n_lost} lost, {r["runqueue"]:.0f} % waiting',
            '-',
            '< 15 %, 0 lost',
            met(r['cpu'] < 15 and n_lost == 0 and bool(sent)),
            '31.8 %',
        )
    ]


def row_robot(tmp: Path) -> list[Row]:
    bag = simulate(tmp / 'arm', '--scenario', 'arm', '--noisy')
    r = bench_node.run(
        bag, rate=1.0, seconds=40.0, ns=f'/targets_{os.getpid()}_robot',
        parameters=['pose_source:=joint_states'],
        topics=['/joint_states', '/wrench', '/robot_description'],
    )  # fmt: skip
    wrench_lost = r['sent_by_topic'].get('/wrench', 0) - r['received'][1]
    return [
        (
            '4 node robot stack (1 kHz + 500 Hz js), 1x',
            f'{r["cpu"]:.1f} % CPU, {wrench_lost} wrenches lost, {r["runqueue"]:.0f} % waiting',
            '-',
            '<= 8 %',
            met(r['cpu'] <= 8),
            '21.5 %',
        )
    ]


def row_solve(tmp: Path) -> list[Row]:
    from fayet_ros import sim

    tool = next(t for t in sim.TOOLS if t.name == 'ruler')
    p = tool.body
    inertia = [float(p.inertia[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]
    bag = simulate(
        tmp / 'ruler', '--duration', '20', '--noise-force', '0.2', '--noise-torque', '0.01',
        '--payload-mass', repr(float(p.mass)), '--payload-com', *map(repr, p.com.tolist()),
        '--payload-inertia', *map(repr, inertia),
    )  # fmt: skip
    lo, hi = tool.bounding_box
    box = ','.join(repr(float(v)) for v in (*lo, *hi))
    r = bench_node.run(
        bag, rate=1.0, seconds=20.0, ns=f'/targets_{os.getpid()}_solve',
        parameters=['window:=0.5', f'bounding_box:=[{box}]'],
    )  # fmt: skip
    s = r['solve']
    if not s:
        raise RuntimeError(f'no solve time in the diagnostics ({r["windows"]} windows)')
    med, top = statistics.median(s), max(s)
    return [
        (
            f'5 node solve, {1e3 * p.mass:.0f} g ruler + box, 0.5 s windows',
            f'median {med:.1f} ms, max {top:.1f} ms ({len(s)} solves, {r["windows"]} windows)',
            '-',
            'med <= 20, max <= 60 ms',
            met(med <= 20 and top <= 60),
            'median 170 ms, max 903 ms',
        )
    ]


def row_contact(tmp: Path) -> list[Row]:
    bag = simulate(tmp / 'pushes', '--noisy', '--pushes', '3', '--seed', '3')
    rate = 2.0
    r = bench_node.run(
        bag, rate=rate, seconds=30.0, ns=f'/targets_{os.getpid()}_contact', contact=True,
        best_effort=True, lag=True,
    )  # fmt: skip
    sent = r['sent_by_topic'].get('/wrench', 0)
    published = r['contacts'][1]
    log = np.array(r['contact_log'], dtype=float).reshape(-1, 2)
    poses = np.array(r['input_log'], dtype=float).reshape(-1, 2)
    # a message is due at start + log time / rate (log time = header stamp in these bags):
    # the earliest pose arrivals date the start
    start = float(np.min(poses[:, 0] - poses[:, 1] / NS / rate)) if len(poses) else np.nan
    lags = log[:, 0] - (start + log[:, 1] / NS / rate)
    lag = float(np.median(lags)) if len(lags) else float('nan')
    stamps = np.round(log[:, 1] / 1e3)  # to the microsecond: the stamps' float rounding
    unique = len(np.unique(stamps))
    share = unique / max(sent, 1)
    # of the inputs from the first contact wrench on (none before an estimate fits: 5 s of
    # the 30 s at the defaults); every 1 ms in the bag
    since = unique / max(1.0, (stamps.max() - stamps.min()) / 1e3 + 1) if unique else 0.0
    one_each = published == sent and unique == len(stamps)
    # bursts: the longest silence between two arrivals (inputs come every 0.5 ms at 2x)
    gap = float(np.max(np.diff(np.sort(log[:, 0])))) if len(log) > 1 else float('nan')
    return [
        (
            '6 ~/contact_wrench best effort, 2x',
            f'{100 * share:.1f} % of stamps ({100 * since:.1f} % from the first one on), '
            f'lag median {1e3 * lag:.0f} ms',
            '-',
            '>= 95 %, <= 50 ms',
            met(share >= 0.95 and lag <= 0.05),
            '23 %, median lag 689 ms',
        ),
        (
            '6 ... one message per input',
            f'{met(one_each)} (node published {published} for {sent} inputs; {len(stamps)} '
            f'received, {unique} stamps; longest gap between arrivals {1e3 * gap:.0f} ms)',
            '-',
            'yes',
            met(one_each),
            '0.5 s bursts',
        ),
    ]


def machine() -> str:
    model = '?'
    for line in Path('/proc/cpuinfo').read_text().splitlines():
        if line.startswith('model name'):
            model = line.split(':', 1)[1].strip()
            break
    return f'{os.cpu_count()} cores, {model}'


def load() -> str:
    return ' '.join(f'{v:.2f}' for v in os.getloadavg())


def main() -> int:
    t0 = time.monotonic()
    print(f'# machine: {machine()}; load average before: {load()}', flush=True)
    steps: list[tuple[str, Callable[[Path], list[Row]]]] = [
        ('1 offline 30 s sqlite3', row_30s),
        ('2 offline 10 min mcap', row_600s),
        ('3 node 7 kHz + 1 kHz', row_node),
        ('4 node robot stack', row_robot),
        ('5 node solve with a box', row_solve),
        ('6 ~/contact_wrench', row_contact),
    ]
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, step in steps:
            started = time.monotonic()
            print(f'{name} ...', end=' ', flush=True)
            try:
                rows += step(Path(tmp))
            except (Exception, SystemExit) as e:  # a failing row must not hide the others
                rows.append((name, f'failed: {str(e)[:120]}', '-', '-', '-', '-'))
            print(f'{time.monotonic() - started:.0f} s', flush=True)
    header: Row = ('row', 'measured', 'baseline (plain)', 'target', 'met', "issue's today")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    print()
    for r in [header, *rows]:
        print(' | '.join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    print(
        f'\n# load average after: {load()}; {time.monotonic() - t0:.0f} s in all; '
        "lag (row 6): a contact wrench's arrival less its input wrench's due time in "
        "fayet_play's pacing, dated by the input poses' arrivals in this process; "
        "% waiting (rows 3-4): the node's threads' time runnable but without a core, per "
        "second of playback (schedstat; high = the CPU share is capped by the machine's load)"
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
