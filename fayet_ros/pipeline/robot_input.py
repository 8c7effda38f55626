"""The body pose from a robot stack's bag, and one read of such a bag.

The body pose as a robot stack provides it (:class:`RobotInput`): from forward kinematics of
the joint states (``joint_states``, with the URDF of a file or of the bag's
``/robot_description``) or from the recorded ``/tf`` and ``/tf_static`` (``tf``). Either is a
converter of each chunk of messages into the pose arrays of the pipeline
(:class:`_JointStateSource`, :class:`_TfSource`), so memory stays bounded and everything
downstream is the same. W is ``base_frame`` (default: the URDF's root link / the root of the
TF tree), B is ``body_frame`` (default: the wrench messages' header.frame_id); when the
sensor's frame S (the wrench's frame_id) is not B, the wrench is moved into B by the fixed
transform between them, and the estimated bias is reported back in S (the recorded stream's
own axes). Errors of the robot description and of the TF tree are
:class:`fayet_ros.robot.model.RobotError` and :class:`fayet_ros.robot.tf.TfError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from fayet_ros import bag
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.core.uncertainty import bias_std_in
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.pipeline.identification import (
    TRUTH_TOPIC,
    Identification,
    PoseSourceInfo,
    RecordingError,
    identification,
    pick_topic,
)
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch

if TYPE_CHECKING:
    from fayet_ros.bag.robot_messages import RobotChunk
    from fayet_ros.robot.model import JointStatePoses, RobotModel
    from fayet_ros.robot.tf import TfPoses

__all__ = ['RobotInput', 'identify_robot']


@dataclass(frozen=True)
class RobotInput:
    """Where the body pose comes from when not from a PoseStamped topic: the joint states on
    ``joint_states`` (topic) by forward kinematics of ``urdf`` (a file; None = the bag's
    ``/robot_description``), or ``tf`` (the bag's /tf and /tf_static). ``base_frame`` W and
    ``body_frame`` B: None = the defaults (module docstring)."""

    joint_states: str | None = None
    urdf: str | None = None
    tf: bool = False
    base_frame: str | None = None
    body_frame: str | None = None

    def __post_init__(self) -> None:
        if (self.joint_states is not None) == self.tf:
            raise RecordingError('expected the poses from joint states or from TF, not both')
        if self.urdf is not None and self.joint_states is None:
            raise RecordingError('a URDF is used with joint states (--joint-states TOPIC)')

    @property
    def kind(self) -> str:
        return 'joint_states' if self.joint_states is not None else 'tf'

    def body(self, sensor: str) -> str:
        """B: ``body_frame``, or else the wrench's frame ``sensor`` (RecordingError when
        neither is known)."""
        body = self.body_frame or sensor
        if not body:
            raise RecordingError(
                'the wrench messages have no header.frame_id: give the body frame with '
                '--body-frame'
            )
        return body


# ---------------------------------------------------------------------- robot pose sources
class _JointStateSource:
    """Joint states → poses of B by forward kinematics of the URDF (module docstring)."""

    def __init__(self, model: RobotModel, robot: RobotInput, urdf: str) -> None:
        self.model, self.robot, self.urdf = model, robot, urdf
        self.poses: JointStatePoses | None = None
        self.sensor = ''

    def start(self, sensor: str) -> None:
        from fayet_ros.robot.model import JointStatePoses

        self.sensor = sensor
        body = self.robot.body(sensor)
        base = self.robot.base_frame or self.model.root
        self.poses = JointStatePoses(self.model, base=base, body=body, sensor=sensor or None)

    def convert(self, chunk: RobotChunk, counts: dict[str, int]) -> PoseBatch:
        from fayet_ros.robot.model import RobotError

        assert self.poses is not None  # start() came first
        js = chunk.joint_states
        if js.undecodable:
            counts['joint_state_undecodable'] = counts.get('joint_state_undecodable', 0) + (
                js.undecodable
            )
        out = self.poses.convert(js.stamps, js.groups)
        for cause, n in out.rejected.items():
            counts[cause] = counts.get(cause, 0) + n
        if out.missing:
            raise RobotError(self.poses.describe_missing(out.missing[0][1]))
        return PoseBatch(out.stamps, out.positions, out.quaternions)

    def finish(self) -> PoseBatch:
        return PoseBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))

    def fixed(self, a: str, b: str) -> np.ndarray | None:
        """``X_a_b`` when both are links joined by fixed joints only, else None."""
        from fayet_ros.robot.model import RobotError

        try:
            return self.model.chain(a, b).fixed_transform()
        except RobotError:
            return None

    def info(self) -> PoseSourceInfo:
        p = self.poses
        assert p is not None
        return PoseSourceInfo(
            'joint_states',
            p.chain.base,
            p.chain.tip,
            self.sensor,
            p.wrench,
            p.chain.actuated,
            self.urdf,
            tuple(self.model.notes),
        )


class _TfSource:
    """/tf and /tf_static → poses of B, interpolated along the chain (module docstring)."""

    def __init__(self, robot: RobotInput) -> None:
        self.robot = robot
        self.poses: TfPoses | None = None
        self.sensor = ''

    def start(self, sensor: str) -> None:
        from fayet_ros.robot.tf import TfPoses

        self.sensor = sensor
        body = self.robot.body(sensor)
        self.poses = TfPoses(base=self.robot.base_frame, body=body, sensor=sensor or None)

    def convert(self, chunk: RobotChunk, counts: dict[str, int]) -> PoseBatch:
        assert self.poses is not None
        self.poses.add(chunk.tf_static, static=True)
        self.poses.add(chunk.tf, static=False)
        return PoseBatch(*self.poses.poses())

    def finish(self) -> PoseBatch:
        assert self.poses is not None
        return PoseBatch(*self.poses.poses(final=True))

    def fixed(self, a: str, b: str) -> np.ndarray | None:
        from fayet_ros.robot.tf import TfError

        assert self.poses is not None
        try:
            return self.poses.tree.fixed(a, b)
        except TfError:
            return None

    def info(self) -> PoseSourceInfo:
        p = self.poses
        assert p is not None
        return PoseSourceInfo('tf', p.base or '', p.body, self.sensor, p.wrench, tuple(p.moving))


def _robot_model(path: str, robot: RobotInput) -> tuple[RobotModel, str]:
    from fayet_ros.bag.messages import ROBOT_DESCRIPTION
    from fayet_ros.bag.robot_messages import read_string
    from fayet_ros.robot.urdf import load_urdf, parse_urdf

    if robot.urdf is not None:
        return load_urdf(robot.urdf), robot.urdf
    text = read_string(path, ROBOT_DESCRIPTION)
    if text is None:
        raise RecordingError(
            f'no {ROBOT_DESCRIPTION} (std_msgs/String) in the bag: give the URDF with --urdf FILE'
        )
    return parse_urdf(text, source=f"the bag's {ROBOT_DESCRIPTION}"), ROBOT_DESCRIPTION


def _moved(wrench: bag.WrenchArrays, transform: WrenchTransform | None) -> WrenchBatch:
    if transform is None or transform.identity:
        return WrenchBatch(wrench.stamps, wrench.forces, wrench.torques)
    forces, torques = transform.apply(wrench.forces, wrench.torques)
    return WrenchBatch(wrench.stamps, forces, torques)


def _in_sensor_axes(estimate: Estimate, transform: WrenchTransform | None) -> Estimate:
    """The estimate with its bias (estimated in B) and the bias's standard deviations back in
    the sensor's axes."""
    if estimate.bias is None or transform is None or transform.identity:
        return estimate
    u = estimate.uncertainty
    std = None if u is None else bias_std_in(u, transform)
    if u is not None and std is not None:
        u = replace(u, std_bias_force=std[0], std_bias_torque=std[1])
    return replace(estimate, bias=transform.back(*estimate.bias), uncertainty=u)


def identify_robot(
    path: str,
    settings: PipelineSettings,
    robot: RobotInput,
    *,
    wrench_topic: str | None,
    progress: Callable[[int, int], None] | None,
) -> Identification:
    """One read of a bag whose poses come from the robot stack (``robot``)."""
    with bag.Bag(path) as opened:
        topics = opened.topics
        wrench_topic = pick_topic(topics, bag.WRENCH_TYPE, wrench_topic, 'wrench')
        truth_record = opened.read_inertia(topic=TRUTH_TOPIC)
    source, pose_topic = _pose_source(path, robot, topics)
    read = {wrench_topic, pose_topic, bag.TF_STATIC_TOPIC if robot.tf else ''}
    total = sum(t.count for t in topics if t.name in read)
    identifier = Identifier(replace(settings, state_file=''))
    history, salvaged = _stream(path, robot, wrench_topic, source, identifier, total, progress)
    final = identifier.flush(cold=True)
    info = source.info()
    if final is not None:
        final = _in_sensor_axes(final, info.wrench_transform)
        history = [_in_sensor_axes(e, info.wrench_transform) for e in history]
        if settings.window is not None:
            history.append(final)
    return identification(
        identifier,
        final,
        warnings=[f'robot description: {note}' for note in info.notes if 'mimic' in note],
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        settings=settings,
        history=history,
        truth=_truth_in_body(truth_record, source, info.body_frame),
        source=info,
        wrench_frame_id=info.sensor_frame,
        salvaged=salvaged,
    )


def _pose_source(
    path: str, robot: RobotInput, topics: list[bag.TopicInfo]
) -> tuple[_JointStateSource | _TfSource, str]:
    """The converter of the robot's messages into poses, and the topic of those messages."""
    if robot.joint_states is None:
        return _TfSource(robot), bag.TF_TOPIC
    pick_topic(topics, bag.JOINT_STATE_TYPE, robot.joint_states, 'joint-states')
    model, urdf = _robot_model(path, robot)
    return _JointStateSource(model, robot, urdf), robot.joint_states


def _stream(
    path: str,
    robot: RobotInput,
    wrench_topic: str,
    source: _JointStateSource | _TfSource,
    identifier: Identifier,
    total: int,
    progress: Callable[[int, int], None] | None,
) -> tuple[list[Estimate], bag.Salvage | None]:
    """The bag's chunks through ``source`` into ``identifier``, the wrench moved into B; the
    estimates of the windows, and what the read of a damaged bag met. The source starts with
    the first wrench (B defaults to its frame): the chunks before it are held until then."""
    history: list[Estimate] = []
    counts: dict[str, int] = {}
    started = False
    held: list[RobotChunk] = []
    done = 0
    chunks = bag.iter_robot_chunks(
        path, wrench_topic=wrench_topic, joint_states_topic=robot.joint_states, tf=robot.tf
    )
    transform: WrenchTransform | None = None
    for chunk in chunks:
        done += len(chunk.wrench) + len(chunk.joint_states) + len(chunk.tf) + len(chunk.tf_static)
        if not started:
            held.append(chunk)
            if not len(chunk.wrench):
                continue
            source.start(chunk.wrench.frame_id)
            started = True
        for c in held or [chunk]:
            pose = source.convert(c, counts)
            if transform is None and source.poses is not None:
                transform = source.poses.wrench
            history += identifier.push(pose, _moved(c.wrench, transform))
        held = []
        if progress is not None:
            progress(done, total)
    if not started:
        raise RecordingError(f'no message on the wrench topic {wrench_topic!r}')
    history += identifier.push(source.finish(), None)
    for cause, n in counts.items():
        identifier.count_rejected(cause, n)
    return history, chunks.salvaged


def _truth_in_body(
    record: bag.InertiaRecord | None, source: _JointStateSource | _TfSource, body_frame: str
) -> InertialParameters | None:
    """The bag's ground truth in B (None when there is none, or no fixed transform from its
    frame to B)."""
    if record is None:
        return None
    truth = InertialParameters(record.mass, record.com, record.inertia)
    if record.frame_id and record.frame_id != body_frame:
        X = source.fixed(body_frame, record.frame_id)  # X_B_truth
        return None if X is None else truth.transformed(X[:3, :3], X[:3, 3])
    return truth
