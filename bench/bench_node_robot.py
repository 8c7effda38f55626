"""Live node figures with poses from joint states: fayet_node (pose_source joint_states) fed
by fayet_play from the 40 s noisy arm recording (joint states 500 Hz, 6 joints; wrench
1 kHz), against the same node fed PoseStamped at 500 Hz + wrench 1 kHz for as long.

For each run: CPU share of the node process (utime + stime from /proc over the playback's
wall time; 100 % = one core), messages received, and for the arm the last estimate's errors
against the truth. The difference of the two CPU shares is what the joint-state path (decode,
forward kinematics, the wrench's frame) costs beyond the pose path. First, that path alone in
this process: 20 s of 500 Hz joint states (6 joints) decoded and turned into poses in the
batches the node pushes them (50 messages, 100 ms), as CPU time of this process per second of
data (target: under 5 % of a core).

    python bench/bench_node_robot.py [--rate R]

Prints figures; asserts nothing (test/test_node_robot.py holds the bars on the estimates).
Every process runs with DDS on localhost only, in a namespace of its own.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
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

from bench_node import NODE, cpu_seconds, env  # noqa: E402
import numpy as np  # noqa: E402

from fayet_ros import bag, sim  # noqa: E402
from fayet_ros.pipeline.recordings import write_arm_recording  # noqa: E402
from fayet_ros.report import as_json, messages  # noqa: E402

SECONDS = 40.0
BATCH = 50  # joint states the node pushes at once at 500 Hz (its _PUSH_PERIOD, 0.1 s)


def joint_state_path_share(seconds: float = 20.0) -> float:
    """CPU seconds per second of data of decoding and forward kinematics of 500 Hz joint
    states (6 joints) in batches of BATCH messages, in this process."""
    from rosbags.typesys import Stores, get_typestore

    from fayet_ros.bag import cdr
    from fayet_ros.robot.live import LiveJointStates

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    rec = sim.arm_experiment(duration=seconds, rng=np.random.default_rng(1))
    js = rec.joint_states
    raws = []
    for i in range(len(js)):
        sec, nsec = divmod(int(js.stamps[i]), 1_000_000_000)
        msg = types['sensor_msgs/msg/JointState'](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec), frame_id=''
            ),
            name=list(js.names),
            position=js.positions[i],
            velocity=np.zeros(6),
            effort=np.zeros(6),
        )
        raws.append(bytes(store.serialize_cdr(msg, 'sensor_msgs/msg/JointState')))
    live = LiveJointStates(hold=5000)
    live.set_description(sim.urdf_text())
    live.set_sensor(sim.SENSOR)
    started = time.process_time()
    poses = 0
    for k in range(0, len(raws), BATCH):
        stamps, groups, _, _ = cdr.decode_joint_states(raws[k : k + BATCH])
        poses += len(live.push(stamps, groups).stamps)
    share = (time.process_time() - started) / seconds
    if poses != len(raws):
        raise SystemExit(f'error: {poses} poses from {len(raws)} joint states')
    return share


def run(path: Path, topics: list[str], parameters: list[str], rate: float, ns: str) -> dict:
    from geometry_msgs.msg import InertiaStamped
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    args = [x for p in parameters for x in ('-p', p)]
    node = subprocess.Popen(
        [*NODE, '--ros-args', '-r', f'__ns:={ns}',
         '-r', '/diagnostics:=diagnostics', '--log-level', 'warn', *args],
        env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    rclpy.init(args=['bench_node_robot'])
    listener = rclpy.create_node('bench_listener', namespace=ns)
    estimates: list[Any] = []
    qos = QoSProfile(
        depth=1000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    sub = listener.create_subscription(InertiaStamped, 'inertia', estimates.append, qos)
    try:
        deadline = time.monotonic() + 20
        while sub.get_publisher_count() < 1 and time.monotonic() < deadline:
            rclpy.spin_once(listener, timeout_sec=0.05)
        remap = ['--ros-args'] + [x for t in topics for x in ('-r', f'{t}:={ns}{t}')]
        player = subprocess.Popen(
            [sys.executable, '-m', 'fayet_ros.ros.play', str(path), '--rate', str(rate),
             '--topics', *topics, '--wait-timeout', '10', *remap],
            env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        cpu0, wall0 = cpu_seconds(node.pid), time.monotonic()
        while player.poll() is None:
            rclpy.spin_once(listener, timeout_sec=0.05)
        cpu, wall = cpu_seconds(node.pid) - cpu0, time.monotonic() - wall0
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            rclpy.spin_once(listener, timeout_sec=0.05)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            node.wait(10)
        except subprocess.TimeoutExpired:
            node.kill()
        listener.destroy_node()
        rclpy.try_shutdown()
    return {'cpu': 100.0 * cpu / wall, 'wall': wall, 'estimates': estimates}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--rate', type=float, default=1.0)
    rate = p.parse_args().rate
    share = joint_state_path_share()
    print(
        f'joint-state path in process (decode + forward kinematics, 500 Hz, batches of '
        f'{BATCH}): {100 * share:.2f} % of a core (target < 5 %)'
    )
    with tempfile.TemporaryDirectory() as tmp:
        rec = sim.arm_experiment(
            duration=SECONDS,
            noise=sim.ARM_NOISY,
            sensor=sim.ARM_SENSOR,
            rng=np.random.default_rng(1),
        )
        arm_bag = Path(tmp) / 'arm'
        write_arm_recording(rec, str(arm_bag))
        pose = sim.payload_experiment(
            duration=SECONDS, pose_rate=500.0, wrench_rate=1000.0, gravity=[0, 0, -9.81],
            noise=sim.NOISY, rng=np.random.default_rng(11),
        )  # fmt: skip
        pose_bag = Path(tmp) / 'pose'
        bag.write_bag(
            pose_bag,
            pose=bag.PoseArrays(pose.pose_stamps, pose.positions, pose.quaternions, 'world'),
            wrench=bag.WrenchArrays(pose.wrench_stamps, pose.forces, pose.torques, 'body'),
        )
        a = run(arm_bag, ['/joint_states', '/wrench', '/robot_description'],
                ['pose_source:=joint_states'], rate, '/bench_robot_js')  # fmt: skip
        b = run(pose_bag, ['/pose', '/wrench'], [], rate, '/bench_robot_pose')
    print(f'{SECONDS:g} s of data at {rate:g}x real time into fayet_node')
    print(f'joint states 500 Hz (6 joints) + wrench 1 kHz: node CPU {a["cpu"]:.1f} % '
          f'({len(a["estimates"])} estimates)')  # fmt: skip
    print(f'pose 500 Hz + wrench 1 kHz:                    node CPU {b["cpu"]:.1f} %')
    print(f'the joint-state path beyond the pose path:     {a["cpu"] - b["cpu"]:+.1f} % of a core')
    if a['estimates']:
        e = as_json.errors(messages.parameters_of_inertia(a['estimates'][-1].inertia), rec.truth)
        print(
            f'last live estimate from joint states: mass {100 * e["mass_rel"]:.4f} %, '
            f'COM {1e3 * e["com_m"]:.4f} mm, inertia {100 * e["inertia_rel"]:.3f} %'
        )
    return 0


if __name__ == '__main__':
    sys.exit(main())
