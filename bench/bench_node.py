"""Live node figures: fayet_node fed by fayet_play, 1 kHz wrench + 500 Hz pose.

Two runs on a simulated noisy payload recording (written once to a temporary bag):

- 1x real time, 60 s of data
- 5x real time, 600 s of data (120 s of wall time)

For each: messages received by the node (its diagnostics) against messages sent (the
player's summary), CPU share of the node process (utime + stime from /proc/<pid>/stat over
the playback's wall time; 100 % = one core), per-window latency from the diagnostics (the
conjugate-gradient solve alone, and the whole window: decode, preprocess, sums, solve,
publish), resident memory (VmRSS from /proc/<pid>/status) after 60 s and after 600 s of data.

Prints figures; asserts nothing. Every process runs with DDS on localhost only, in a
namespace of its own.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from typing import Any, Sequence

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from fayet_ros import bag, sim  # noqa: E402

POSE_RATE, WRENCH_RATE = 500.0, 1000.0
NOISE = sim.Noise(position=1e-4, orientation=1e-3, force=0.2, torque=0.01)
CLK_TCK = os.sysconf('SC_CLK_TCK')
# fayet_node as installed and launched: its console entry (one BLAS thread,
# fayet_ros/console.py); ``python -m fayet_ros.ros.node`` would also run OpenBLAS's threads
NODE = [sys.executable, '-c', 'import sys; from fayet_ros.console import node; sys.exit(node())']


def write_recording(path: Path, seconds: float) -> None:
    rec = sim.payload_experiment(
        duration=seconds,
        pose_rate=POSE_RATE,
        wrench_rate=WRENCH_RATE,
        gravity=[0.0, 0.0, -9.81],
        noise=NOISE,
        rng=np.random.default_rng(11),
    )
    t = rec.truth
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, 'body'),
        inertia=bag.InertiaRecord(int(rec.pose_stamps[0]), 'body', t.mass, t.com, t.inertia),
    )


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def runqueue_seconds(pid: int) -> float:
    """Time the threads of a process waited, runnable, for a core [s] (schedstat): on a
    loaded machine, what the CPU share does not show."""
    total = 0
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            total += int((task / 'schedstat').read_text().split()[1])
        except (FileNotFoundError, ProcessLookupError, IndexError):
            pass  # a thread that ended, or no schedstat in this kernel
    return total / 1e9


def rss_mb(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    return float('nan')


def env() -> dict[str, str]:
    e = dict(os.environ)
    e['PYTHONPATH'] = os.pathsep.join([str(REPO), *filter(None, [e.get('PYTHONPATH')])])
    return e


def run(
    bag_path: Path,
    *,
    rate: float,
    seconds: float,
    ns: str,
    contact: bool = False,
    best_effort: bool = False,
    lag: bool = False,
    parameters: Sequence[str] = (),
    topics: Sequence[str] = ('/pose', '/wrench'),
) -> dict[str, Any]:
    """One playback into a fresh node; the figures of it. ``contact``: a subscriber of
    ``~/contact_wrench`` too (the node computes it only while someone subscribes), logged as
    (arrival, header stamp); ``best_effort``: its reliability; ``lag``: the input poses logged
    likewise (their arrivals date the player's schedule). ``parameters``: the node's
    ``name:=value``; ``topics``: the ones played."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    import rclpy
    import rclpy.executors
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    windows: dict[int, dict[str, str]] = {}
    rss_at: dict[float, float] = {}
    node = subprocess.Popen(
        [
            *NODE, '--ros-args', '-r', f'__ns:={ns}',
            '-r', '/diagnostics:=diagnostics', '--log-level', 'warn',
            *[x for p in parameters for x in ('-p', p)],
        ],
        env=env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    rclpy.init(args=['bench_node'])
    listener = rclpy.create_node('bench_listener', namespace=ns)
    # one executor for the whole run: rclpy.spin_once(node) adds and removes the node at each
    # call, a new wait set per callback, too slow for kHz topics on a loaded machine
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(listener)

    def on_diagnostics(msg: Any) -> None:
        for status in msg.status:
            if status.name == 'fayet_node: identification':
                values = {kv.key: kv.value for kv in status.values}
                windows[int(values['windows'])] = values
                duration = float(values['data duration (s)'])
                for mark in (60.0, 600.0):
                    if mark not in rss_at and duration >= mark - 1.5:
                        rss_at[mark] = rss_mb(node.pid)

    sub = listener.create_subscription(
        DiagnosticArray, 'diagnostics', on_diagnostics, QoSProfile(depth=1000)
    )
    contacts: list[tuple[float, int]] = []
    inputs: list[tuple[float, int]] = []

    def logger(log: list[tuple[float, int]]) -> Any:
        # raw CDR, no message object: the header stamp follows the 4-byte encapsulation
        def on_raw(raw: bytes) -> None:
            sec, nanosec = struct.unpack_from('<iI', raw, 4)
            log.append((time.monotonic(), sec * 1_000_000_000 + nanosec))

        return on_raw

    if contact:
        reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
        listener.create_subscription(
            WrenchStamped, f'{ns}/fayet_node/contact_wrench', logger(contacts),
            QoSProfile(depth=1000, reliability=reliability), raw=True,
        )  # fmt: skip
    if lag:
        listener.create_subscription(
            PoseStamped, f'{ns}/pose', logger(inputs), QoSProfile(depth=1000), raw=True
        )
    try:
        deadline = time.monotonic() + 20
        while sub.get_publisher_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        player = subprocess.Popen(
            [
                sys.executable, '-m', 'fayet_ros.ros.play', str(bag_path), '--rate', str(rate),
                '--duration', str(seconds), '--topics', *topics, '--wait-timeout', '10',
                '--ros-args', *[x for t in topics for x in ('-r', f'{t}:={ns}{t}')],
            ],
            env=env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        cpu0, wall0 = cpu_seconds(node.pid), time.monotonic()
        waited0 = runqueue_seconds(node.pid)
        play_cpu0 = cpu_seconds(player.pid)
        play_cpu, read_at = 0.0, 0.0
        while player.poll() is None:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() < read_at:
                continue  # /proc read a few times a second, not once per message
            read_at = time.monotonic() + 0.2
            try:
                play_cpu = cpu_seconds(player.pid) - play_cpu0
            except (FileNotFoundError, ProcessLookupError):
                pass
        cpu, wall = cpu_seconds(node.pid) - cpu0, time.monotonic() - wall0
        waited = runqueue_seconds(node.pid) - waited0
        play_err = player.stderr.read() if player.stderr else ''
        # the end of the stream: the node flushes it after 1 s of silence
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if windows and int(windows[max(windows)]['flushes']) >= 1:
                break
        rss_end = rss_mb(node.pid)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(10)
        except subprocess.TimeoutExpired:
            node.kill()
        executor.shutdown()
        listener.destroy_node()
        rclpy.try_shutdown()
    line = next((x for x in play_err.splitlines() if 'published' in x), '')
    sent = {}
    if '(' in line:
        for item in line[line.index('(') + 1 : line.rindex(')')].split(', '):
            name, n = item.rsplit(' ', 1)
            sent[name] = int(n)
    last = windows[max(windows)] if windows else {}
    solves = [float(v['solve time (ms)']) for v in windows.values() if 'solve time (ms)' in v]
    totals = [
        float(v['window processing time (ms)'])
        for v in windows.values()
        if v['window processing time (ms)'] != 'nan'
    ]
    return {
        'rate': rate,
        'seconds': seconds,
        'sent': (sent.get('/pose', 0), sent.get('/wrench', 0)),
        'sent_by_topic': sent,
        'received': (
            int(last.get('pose messages received', 0)),
            int(last.get('wrench messages received', 0)),
        ),
        'rejected': int(last.get('rejected', -1)),
        'cpu': 100.0 * cpu / wall,
        'runqueue': 100.0 * waited / wall,
        'play_cpu': 100.0 * play_cpu / wall,
        'wall': wall,
        'windows': len(windows),
        'solve': solves,
        'window': totals,
        'rss': {**rss_at, 'end': rss_end},
        'mass': last.get('mass (kg)', '?'),
        'contact': contact,
        'contacts': (len(contacts), int(last.get('contact wrenches published', 0))),
        'contact_log': contacts,
        'input_log': inputs,
        'diagnostics': last,
    }


def main() -> int:
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'payload_600s'
        t0 = time.monotonic()
        write_recording(path, 600.0)
        print(
            f'recording: 600 s, pose {POSE_RATE:g} Hz + wrench {WRENCH_RATE:g} Hz '
            f'(written in {time.monotonic() - t0:.1f} s)',
            flush=True,
        )
        for rate, seconds, contact in ((1.0, 60.0, False), (1.0, 60.0, True), (5.0, 600.0, False)):
            what = ' with a ~/contact_wrench subscriber' if contact else ''
            print(f'playing {seconds:g} s at {rate:g}x{what} ...', flush=True)
            ns = f'/bench_{os.getpid()}_{rate:g}_{int(contact)}'
            runs.append(run(path, rate=rate, seconds=seconds, ns=ns, contact=contact))
    print()
    print(
        f'{"playback":>14} | {"pose recv/sent":>15} | {"wrench recv/sent":>17} | '
        f'{"node CPU":>8} | {"play CPU":>8} | {"solve ms med/max":>16} | '
        f'{"window ms med/max":>17} | {"RSS 60 s":>8} | {"RSS end":>8}'
    )
    for r in runs:
        s, w = r['solve'], r['window']
        solve = f'{statistics.median(s):7.2f}/{max(s):<8.2f}'
        window = f'{statistics.median(w):7.2f}/{max(w):<9.2f}'
        print(
            f'{r["seconds"]:5g} s at {r["rate"]:g}x | '
            f'{r["received"][0]:>7}/{r["sent"][0]:<7} | {r["received"][1]:>8}/{r["sent"][1]:<8} | '
            f'{r["cpu"]:7.1f}% | {r["play_cpu"]:7.1f}% | '
            f'{solve} | {window} | '
            f'{r["rss"].get(60.0, float("nan")):6.1f}MB | {r["rss"]["end"]:6.1f}MB'
        )
    for r in runs:
        lost = (r['sent'][0] - r['received'][0]) + (r['sent'][1] - r['received'][1])
        print(
            f'{r["seconds"]:g} s at {r["rate"]:g}x: {lost} messages lost, {r["rejected"]} '
            f'rejected, {r["windows"]} windows in {r["wall"]:.1f} s, final mass {r["mass"]} kg'
        )
        if r['contact']:
            got, published = r['contacts']
            print(
                f'  with the ~/contact_wrench subscriber: node CPU {r["cpu"]:.1f} %, '
                f'{published} contact wrenches published, {got} received by the subscriber'
            )
    big = runs[-1]['rss']
    if 60.0 in big:
        print(
            f'resident memory 600 s / 60 s of data: {big["end"] / big[60.0]:.2f} (1.0 = bounded)'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
