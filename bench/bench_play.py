"""fayet_play's pacing: how near their deadlines the messages arrive.

fayet_play publishes each message at ``start + (log time - first log time) / rate``; a
subscriber in this process takes the poses of a 10 s noisy payload recording (pose 200 Hz,
wrench 1 kHz) played at 2x and 1x with /clock at 50 Hz. For each run: the arrival span
against the log span / rate, the spread of the arrival lags (arrival - deadline, less their
median: 0 = every message on time), the share of poses more than 10 ms off the median lag, and
the /clock messages per second of playback (asked: 50).

    python bench/bench_play.py

Prints figures; asserts nothing (test/test_play.py checks what no load can break: no message
before its deadline). Every process runs with DDS on localhost only, in a namespace of its own.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'bench'))

from bench_node import env  # noqa: E402
import numpy as np  # noqa: E402

from fayet_ros import bag, sim  # noqa: E402

SECONDS = 10.0
CLOCK = 50.0
_NS = 1_000_000_000


def write_recording(path: Path) -> None:
    rec = sim.payload_experiment(
        duration=SECONDS,
        gravity=[0.0, 0.0, -9.81],
        noise=sim.NOISY,
        rng=np.random.default_rng(4),
    )
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, 'body'),
    )


def run(path: Path, rate: float, ns: str) -> dict[str, Any]:
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    rclpy.init(args=['bench_play'])
    listener = rclpy.create_node('bench_play_listener', namespace=ns)
    poses: list[tuple[float, int]] = []
    clocks: list[float] = []
    qos = QoSProfile(depth=100_000, reliability=ReliabilityPolicy.RELIABLE)
    listener.create_subscription(
        PoseStamped,
        'pose',
        lambda m: poses.append(
            (time.monotonic(), m.header.stamp.sec * _NS + m.header.stamp.nanosec)
        ),
        qos,
    )
    listener.create_subscription(Clock, 'clock', lambda m: clocks.append(time.monotonic()), qos)
    remap = ['--ros-args'] + [
        x for t in ('/pose', '/wrench', '/clock') for x in ('-r', f'{t}:={ns}{t}')
    ]
    try:
        player = subprocess.Popen(
            [sys.executable, '-m', 'fayet_ros.ros.play', str(path), '--rate', f'{rate:g}',
             '--clock', f'{CLOCK:g}', '--wait-timeout', '30', '--quiet', *remap],
            env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        while player.poll() is None:
            rclpy.spin_once(listener, timeout_sec=0.01)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            rclpy.spin_once(listener, timeout_sec=0.01)
    finally:
        listener.destroy_node()
        rclpy.try_shutdown()
    arrivals = np.array([t for t, _ in poses])
    stamps = np.array([s for _, s in poses], dtype=np.int64)
    deadlines = (stamps - stamps[0]) / _NS / rate
    lag = arrivals - arrivals[0] - deadlines
    spread = lag - np.median(lag)
    span = arrivals[-1] - arrivals[0]
    played = max(clocks[-1] - clocks[0], 1e-9) if len(clocks) > 1 else float('nan')
    return {
        'rate': rate,
        'poses': poses,
        'span': span,
        'expected': deadlines[-1],
        'spread': float(np.abs(spread).max()),
        'off': float(np.mean(np.abs(spread) > 0.01)),
        'clock_rate': (len(clocks) - 1) / played,
    }


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'payload_10s'
        write_recording(path)
        runs = [
            run(path, rate, f'/bench_play_{os.getpid()}_{i}') for i, rate in enumerate((2.0, 1.0))
        ]
    print(
        f'{SECONDS:g} s of the noisy payload (pose 200 Hz, wrench 1 kHz) played into a subscriber'
    )
    for r in runs:
        print(
            f'x{r["rate"]:g}: {len(r["poses"])} poses over {r["span"]:.3f} s of arrivals '
            f'(log span / rate {r["expected"]:.3f} s), arrival lag spread max '
            f'{1e3 * r["spread"]:.1f} ms, {100 * r["off"]:.1f} % of poses > 10 ms off; '
            f'/clock {r["clock_rate"]:.1f} Hz (asked {CLOCK:g})'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
