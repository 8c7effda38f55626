"""Simulated recordings written as rosbag2, as a recorder would: a body's pose and wrench
(:mod:`fayet_ros.sim.simulate`), or an arm's wrench with its joint states or TF
(:mod:`fayet_ros.sim.arm`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fayet_ros import bag

if TYPE_CHECKING:  # the simulator imports scipy: not on the offline path
    from fayet_ros.sim.arm import ArmRecording
    from fayet_ros.sim.recording import Recording

__all__ = ['write_recording', 'write_arm_recording']


def write_recording(rec: Recording, path: str, *, storage: str = 'mcap') -> None:
    """Write a simulated :class:`fayet_ros.sim.simulate.Recording` as a rosbag2: ``/pose``,
    ``/wrench`` and the truth on ``/ground_truth/inertia``."""
    wrench_frame_id = 'body' if rec.wrench_frame == 'body' else 'world'
    bag.write_bag(
        path,
        pose=bag.PoseArrays(rec.pose_stamps, rec.positions, rec.quaternions, 'world'),
        wrench=bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, wrench_frame_id),
        inertia=bag.InertiaRecord(
            int(rec.pose_stamps[0]), 'body', rec.truth.mass, rec.truth.com, rec.truth.inertia
        ),
        storage=storage,
    )


def write_arm_recording(
    rec: ArmRecording,
    path: str,
    *,
    tf: bool = False,
    storage: str = 'mcap',
    compress: bool = True,
) -> None:
    """Write a simulated arm recording (:mod:`fayet_ros.sim.arm`) as a robot stack
    records it: ``/wrench``, ``/robot_description``, the truth on ``/ground_truth/inertia``,
    and ``/joint_states``, or (``tf``) ``/tf`` and ``/tf_static`` from the joint states as
    robot_state_publisher makes them."""
    from fayet_ros import bag
    from fayet_ros.bag.arrays import TfTransforms
    from fayet_ros.core.transforms import to_pose
    from fayet_ros.robot.urdf import parse_urdf
    from fayet_ros.sim.arm import tf_of_joint_states

    t = rec.truth
    js = rec.joint_states
    inertia = bag.InertiaRecord(int(js.stamps[0]), rec.wrench_frame, t.mass, t.com, t.inertia)
    wrench = bag.WrenchArrays(rec.wrench_stamps, rec.forces, rec.torques, rec.wrench_frame)
    if not tf:
        bag.write_robot_bag(
            path, wrench=wrench, joint_states=js, robot_description=rec.urdf, inertia=inertia,
            storage=storage, compress=compress,
        )  # fmt: skip
        return
    dynamic, static = tf_of_joint_states(parse_urdf(rec.urdf), js)

    def rows(edges: dict, stamps: np.ndarray) -> TfTransforms:
        parts = []
        for (parent, child), X in edges.items():
            pos, quat = to_pose(np.broadcast_to(X, (stamps.size, 4, 4)))
            parts.append((stamps, [parent] * stamps.size, [child] * stamps.size, pos, quat))
        return TfTransforms(
            np.concatenate([p[0] for p in parts]),
            [name for p in parts for name in p[1]],
            [name for p in parts for name in p[2]],
            np.concatenate([p[3] for p in parts]),
            np.concatenate([p[4] for p in parts]),
        )

    bag.write_robot_bag(
        path, wrench=wrench, robot_description=rec.urdf, inertia=inertia,
        tf=rows(dynamic, js.stamps), tf_static=rows(static, js.stamps[:1]),
        storage=storage, compress=compress,
    )  # fmt: skip
