"""What ``fayet_node`` has taken from its input subscriptions and not yet pushed into the
pipeline: the two inboxes (:mod:`fayet_ros.ros.inbox`, messages still serialized) and the
arrays decoded from them, held until the node's next push.

Decoding happens at a push, or at each take while ``~/contact_wrench`` has a subscriber (its
wrenches go out as they are taken); joint states stay serialized until the push (one
forward kinematics of the whole batch) unless the causal contact wrench needs their poses
at once. The wrench is moved from the sensor's frame into B when they differ.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.robot.live import LiveJointStates
from fayet_ros.ros.inbox import Inbox, decode_joint_states

__all__ = ['NO_POSES', 'NO_WRENCHES', 'Intake']

NO_POSES = PoseBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
NO_WRENCHES = WrenchBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))

_Held = list[tuple[NDArray[np.int64], NDArray[np.float64]]]


class Intake:
    """The input taken and not yet pushed: ``pose`` and ``wrench`` inboxes, and what was
    decoded from them, (stamps, values) per decoding; rejections counted into
    ``identifier``, robot errors said through ``error`` (once per new one)."""

    def __init__(
        self,
        pose: Inbox,
        wrench: Inbox,
        *,
        identifier: Identifier,
        robot: LiveJointStates | None,
        error: Callable[[str], None],
    ) -> None:
        self.pose, self.wrench = pose, wrench
        self.identifier, self.robot, self._error = identifier, robot, error
        self.wrench_frame: str | None = None  # header.frame_id of the first wrench
        self._held_pose: _Held = []
        self._held_wrench: _Held = []

    @property
    def holding(self) -> bool:
        """Input taken that the pipeline has not had yet."""
        return bool(self._held_pose or self._held_wrench or self.pose.raws or self.wrench.raws)

    def take(self, limit: int) -> int:
        """Take what the subscriptions queued (at most ``limit`` each); how many."""
        return self.pose.drain(limit) + self.wrench.drain(limit)

    def decode(self, *, kinematics: bool = False) -> tuple[PoseBatch, WrenchBatch]:
        """The poses and wrenches the inboxes hold, decoded (inboxes emptied, those left out
        counted) and held; the batches of them: the wrench in B when it is moved from the
        sensor's frame; no poses from joint states unless ``kinematics`` (they wait in their
        inbox, serialized, for one forward kinematics of the whole batch)."""
        counted = self.identifier.count_rejected
        for i in (self.pose, self.wrench):
            counted(f'{i.kind}_too_large', i.too_large)
            i.too_large = 0
        ws, wv, bad, frame_id = self.wrench.decode_wrenches()
        counted('wrench_undecodable', bad)
        if frame_id is not None and self.wrench_frame is None:
            self.wrench_frame = frame_id
        robot = self.robot
        if robot is not None and self.wrench_frame is not None:
            was = robot.error
            robot.set_sensor(self.wrench_frame)
            if robot.error and robot.error != was:
                self._error(robot.error)
        forces, torques = wv[:, :3], wv[:, 3:]
        moved = robot.wrench if robot is not None else None
        if moved is not None and len(ws):
            forces, torques = moved.apply(forces, torques)
            wv = np.column_stack([forces, torques])
        if len(ws):
            self._held_wrench.append((ws, wv))
        ps, pv = np.zeros(0, np.int64), np.zeros((0, 7))
        if robot is None and self.pose.raws:
            ps, pv, bad = self.pose.decode()
            counted('pose_undecodable', bad)
        elif robot is not None and kinematics and self.pose.raws:
            # the causal contact wrench needs the newest poses now: FK of this take's batch
            ps, positions, quaternions = self._joint_state_poses()
            pv = np.column_stack([positions, quaternions])
        if len(ps):
            self._held_pose.append((ps, pv))
        return PoseBatch(ps, pv[:, :3], pv[:, 3:]), WrenchBatch(ws, forces, torques)

    def batches(self) -> tuple[PoseBatch, WrenchBatch]:
        """What is held as one pose and one wrench batch (emptied)."""
        self.decode()
        ws, wv = _joined(self._held_wrench, 6)
        self._held_wrench = []
        if self.robot is not None and self.pose.raws:  # one FK of the joint states held
            js, positions, quaternions = self._joint_state_poses()
            if len(js):
                self._held_pose.append((js, np.column_stack([positions, quaternions])))
        ps, pv = _joined(self._held_pose, 7)
        self._held_pose = []
        return PoseBatch(ps, pv[:, :3], pv[:, 3:]), WrenchBatch(ws, wv[:, :3], wv[:, 3:])

    def drop(self) -> None:
        """Forget what is held (a reset)."""
        for inbox in (self.pose, self.wrench):
            inbox.raws.clear()
        self._held_pose, self._held_wrench = [], []

    def _joint_state_poses(self) -> PoseBatch:
        """The joint states taken so far as poses of B (forward kinematics, one batch)."""
        robot = self.robot
        assert robot is not None
        raws, self.pose.raws = self.pose.raws, []
        stamps, groups, bad = decode_joint_states(raws)
        self.identifier.count_rejected('joint_state_undecodable', bad)
        error = robot.error
        pose = robot.push(stamps, groups)
        for cause, n in robot.take_rejected().items():
            self.identifier.count_rejected(cause, n)
        if robot.error and robot.error != error:
            self._error(robot.error)
        return pose


def _joined(held: _Held, width: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    if not held:
        return np.zeros(0, np.int64), np.zeros((0, width))
    if len(held) == 1:
        return held[0]
    return np.concatenate([h[0] for h in held]), np.concatenate([h[1] for h in held])
