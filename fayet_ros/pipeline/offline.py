"""Offline identification of a recording: a bag's messages through the pipeline.

:func:`identify_bag` streams the pose and wrench topics of a rosbag2 (read by
:mod:`fayet_ros.bag.reader`) through one :class:`~fayet_ros.pipeline.identifier.Identifier` and
returns an :class:`Identification`: the final estimate, the counters, and with a window the
estimate over time. ``fayet_identify`` prints it (:mod:`fayet_ros.report.table`).

:func:`bag_sums` is the per-bag work of ``fayet_fleet``: the same identification, returned
as the estimator's state in plain arrays (running sums, block scores, estimate, counters;
never the samples), which :meth:`fayet_ros.core.estimator.Estimator.merge` adds across the bags
of one payload.

Errors a user can mend (no such topic, two candidate topics) are :class:`RecordingError`;
the bag layer's are :class:`fayet_ros.bag.errors.BagError`.

Pose sources (:class:`RobotInput`): the body pose comes from the bag's PoseStamped topic, or
as a robot stack provides it, from forward kinematics of the joint states
(``joint_states``, with the URDF of a file or of the bag's ``/robot_description``) or from
the recorded ``/tf`` and ``/tf_static`` (``tf``). Either is a converter of each chunk of
messages into the pose arrays of the pipeline (:class:`_JointStateSource`,
:class:`_TfSource`), so memory stays bounded and everything downstream is the same. W is
``base_frame`` (default: the URDF's root link / the root of the TF tree), B is
``body_frame`` (default: the wrench messages' header.frame_id); when the sensor's frame S
(the wrench's frame_id) is not B, the wrench is moved into B by the fixed transform between
them, and the estimated bias is reported back in S (the recorded stream's own axes). Errors
of the robot description and of the TF tree are :class:`fayet_ros.robot.model.RobotError` and
:class:`fayet_ros.robot.tf.TfError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.core.estimator import Estimator, EstimatorSettings
from fayet_ros.core.fit import Fit
from fayet_ros.core.gravity import earth_gravity, format_vector, gravity_candidates
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.core.uncertainty import bias_std_in
from fayet_ros.pipeline.identifier import (
    MIN_SAMPLES,
    PARTS,
    Estimate,
    Identifier,
    PipelineSettings,
    Segment,
)
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.preprocess.stages.fir import smallest_cutoff
from fayet_ros.preprocess.stages.gaps import Gaps

if TYPE_CHECKING:  # the simulator imports scipy: not on the offline path
    from fayet_ros.bag.arrays import RobotChunk
    from fayet_ros.robot.model import JointStatePoses, RobotModel
    from fayet_ros.robot.tf import TfPoses
    from fayet_ros.sim.arm import ArmRecording
    from fayet_ros.sim.recording import Recording

__all__ = [
    'TRUTH_TOPIC',
    'OFFLINE',
    'RecordingError',
    'RobotInput',
    'PoseSourceInfo',
    'Identification',
    'pick_topic',
    'identify_bag',
    'no_samples_error',
    'bag_sums',
    'write_recording',
    'write_arm_recording',
]

TRUTH_TOPIC = '/ground_truth/inertia'
#: Offline: one estimate at the end, from however little data there is; the defaults of
#: fayet_identify (a body-frame wrench, its offset estimated).
OFFLINE = PipelineSettings(
    window=None, min_duration=0.0, estimator=EstimatorSettings(bias=True), on_change='warn'
)


class RecordingError(Exception):
    """The recording cannot be identified as asked (a topic missing, ambiguous, mistyped)."""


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


@dataclass(frozen=True)
class PoseSourceInfo:
    """How the poses were made: ``kind`` (pose, joint_states, tf), W, B, the sensor's frame S
    (the wrench's frame_id), ``wrench_transform`` X_B_S (None: the wrench is in B already),
    the chain's joints (``joints``) or moving TF frames, the URDF's source and notes."""

    kind: str
    base_frame: str = ''
    body_frame: str = ''
    sensor_frame: str = ''
    wrench_transform: WrenchTransform | None = None
    joints: tuple[str, ...] = ()
    urdf: str = ''
    notes: tuple[str, ...] = ()


@dataclass
class Identification:
    """Outcome of :func:`identify_bag`.

    ``estimate``: the final :class:`~fayet_ros.pipeline.identifier.Estimate` (None when no solve
    was possible); ``samples``, ``duration`` [s]: in the sums; ``rejected``, ``events``: counts
    by cause; ``messages``: (pose, wrench) messages read; ``history``: the estimate of each
    window (with a window); ``truth``: the bag's ``/ground_truth/inertia``, if any;
    ``warnings``: lines for the user (e.g. a frame that does not match the convention);
    ``estimator``: the :class:`~fayet_ros.core.estimator.Estimator` holding the running sums;
    ``gaps``: the gaps of the ``pose`` and ``wrench`` streams' header stamps.
    ``measured_gravity``: the gravity the mean measured force points against (W, of the
    magnitude set; None: no wrench met a pose).
    ``lowpass``: the low-pass's taps (0: none) and the pose rate [Hz] it was designed for,
    ``longest_run``: the samples of the longest unbroken run into it.
    """

    estimate: Estimate | None
    samples: int
    duration: float
    rejected: dict[str, int]
    events: dict[str, int]
    messages: tuple[int, int]
    pose_topic: str
    wrench_topic: str
    settings: PipelineSettings
    history: list[Estimate] = field(default_factory=list)
    truth: InertialParameters | None = None
    warnings: list[str] = field(default_factory=list)
    source: PoseSourceInfo = PoseSourceInfo('pose')
    wrench_frame_id: str = ''  # header.frame_id of the wrench messages
    salvaged: bag.Salvage | None = None  # what the read of a damaged bag met
    passes: int = 1  # reads of the bag (2: again with the clock offset found)
    estimator: Estimator | None = None
    # the payload's segments between changes (on_change reset): the closed ones, then the
    # last, whose estimate is ``estimate``
    segments: list[Segment] = field(default_factory=list)
    gaps: dict[str, Gaps] = field(default_factory=dict)
    measured_gravity: NDArray[np.float64] | None = None
    lowpass: tuple[int, float] = (0, 0.0)
    longest_run: int = 0

    @property
    def parameters(self) -> InertialParameters | None:
        return self.estimate.parameters if self.estimate else None


def pick_topic(topics: list[bag.TopicInfo], msgtype: str, given: str | None, what: str) -> str:
    """The topic of ``msgtype`` to read: ``given``, checked, or the only one in the bag."""
    listing = ', '.join(f'{t.name} [{t.msgtype}]' for t in topics) or 'none'
    if given is not None:
        match = [t for t in topics if t.name == given]
        if not match:
            raise RecordingError(f'no topic {given!r} in the bag; topics: {listing}')
        if match[0].msgtype != msgtype:
            raise RecordingError(
                f'topic {given!r} has type {match[0].msgtype}, expected {msgtype}'
            )
        return given
    candidates = [t.name for t in topics if t.msgtype == msgtype]
    if not candidates:
        raise RecordingError(f'no {msgtype} topic in the bag ({what} stream); topics: {listing}')
    if len(candidates) > 1:
        raise RecordingError(
            f'{len(candidates)} {msgtype} topics in the bag ({", ".join(candidates)}); '
            f'choose one with --{what}-topic'
        )
    return candidates[0]


def _frame_warning(pose_frame: str, wrench_frame_id: str, wrench_frame: str) -> str | None:
    # the wrench's header frame_id says which axes it is in; a mismatch with the chosen
    # convention is the most common way to get a wrong estimate, so say it
    if wrench_frame == 'body' and wrench_frame_id and wrench_frame_id == pose_frame:
        return (
            f"the wrench is stamped in {wrench_frame_id!r}, the pose's parent frame; "
            'if it is expressed in world axes, use --wrench-frame world'
        )
    if wrench_frame == 'world' and pose_frame and wrench_frame_id not in ('', pose_frame):
        return (
            f'--wrench-frame world, but the wrench is stamped in {wrench_frame_id!r} '
            f'and the pose in {pose_frame!r}'
        )
    return None


# A clock offset estimated above this [s] is applied to the stamps and the bag read again:
# the estimate is first-order in the offset (docs/method.md §3.15), exact once it is small
# (measured, 4 ms late: mass 0.09 % in one pass, 0.004 % in two, as with the true offset)
LAG_REPASS = 5e-4


def identify_bag(
    path: str,
    settings: PipelineSettings = OFFLINE,
    *,
    pose_topic: str | None = None,
    wrench_topic: str | None = None,
    robot: RobotInput | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Identification:
    """Identify from a bag: every message through the pipeline, then a cold solve at the end
    (the same answer with or without windows). With ``settings.window``, also an estimate
    per window of data, as the node makes them (``history``). ``robot``: the poses from the
    joint states or TF instead of a PoseStamped topic. ``progress(done, total)`` is called
    after each chunk of messages. With the clock offset estimated
    (``settings.estimator.lag``) and found above ``LAG_REPASS``, the bag is read a second
    time with the wrench stamps corrected by it."""
    if robot is not None and pose_topic is not None:
        raise RecordingError(
            'the pose comes from a PoseStamped topic or from the robot (joint states, '
            'TF), not both'
        )
    res = _identify_pass(path, settings, pose_topic, wrench_topic, robot, progress)
    est = res.estimate
    offset = est.time_offset if est is not None else None
    if settings.estimator.lag and offset is not None:
        if abs(offset - settings.time_offset) >= LAG_REPASS:
            corrected = replace(settings, time_offset=offset)
            res = _identify_pass(path, corrected, pose_topic, wrench_topic, robot, progress)
            res.passes = 2
    fit = res.estimate.fit if res.estimate is not None else None
    if fit is not None and not fit.ok and _unexplained(fit, settings):
        _diagnose(res, path, settings, pose_topic, wrench_topic, robot)
    return res


def _unexplained(fit: Fit, settings: PipelineSettings) -> bool:
    """Whether no cause the sums can test explains a misfit (contacts aside; gravity only
    as the suspect of its direction, whose magnitude is the Earth's)."""
    causes = set(fit.causes) - {'contact'}
    if earth_gravity(settings.preprocess.gravity):
        causes -= {'gravity'}
    return not causes


# The wrench's axes a user most often gets wrong, tried when the fit fails for no reason
# the sums can name: the sensor turned about its axis, or upside down (rotation matrices
# that take the recorded axes to B)
_TURNS = (
    ('turned 90 deg about z', np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])),
    ('turned -90 deg about z', np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])),
    ('turned 180 deg about z', np.diag([-1.0, -1.0, 1.0])),
    ('upside down (180 deg about x)', np.diag([1.0, -1.0, -1.0])),
)
# The measured gravity this far [deg] from the one set: its candidates are tried first
_GRAVITY_FIRST = 5.0


class _Trial(NamedTuple):
    """A reading of the bag to try: the cause it names, its settings, the wrench's axes
    turned (None: as recorded) and the line that names it, given the fit's ratio."""

    cause: str
    settings: PipelineSettings
    turn: NDArray | None
    says: Callable[[float], str]


def _diagnose(
    res: Identification,
    path: str,
    settings: PipelineSettings,
    pose_topic: str | None,
    wrench_topic: str | None,
    robot: RobotInput | None,
) -> None:
    """The fit failed and the sums name no cause: read the bag again with the wrench in the
    other frame (world <-> body), with the sensor's axes turned the usual ways (poses from a
    PoseStamped topic), and with gravity along the candidates of
    :func:`~fayet_ros.core.fit.gravity_candidates`; the first that fits is named in the
    fit's warnings (docs/method.md §3.16; a suspect of gravity it settles is dropped). The
    trials start from the settings given (an offset learnt from a misfit is no guide). Only
    on a failed fit, so a good recording never pays for it."""
    est = res.estimate
    assert est is not None and est.fit is not None
    base = replace(settings, window=None)
    pre = base.preprocess
    head = f'the fit is {est.fit.residual_ratio:.0f}x the noise'
    frames: list[_Trial] = []
    if robot is None:
        other = 'world' if pre.wrench_frame == 'body' else 'body'
        frames.append(_frame_trial(
            f'with the wrench in {other} axes (--wrench-frame {other})',
            replace(base, preprocess=replace(pre, wrench_frame=other),
                    estimator=replace(base.estimator, bias=other == 'body')),
            None, head,
        ))  # fmt: skip
        if pre.wrench_frame == 'body':
            frames += [
                _frame_trial(f"with the sensor's axes {name}", base, R, head) for name, R in _TURNS
            ]
    frame = f' {res.source.base_frame}' if res.source.base_frame else ''
    where = f' (in the base frame{frame}; node parameter gravity)'
    gravities = [
        _gravity_trial(g, base, head, where)
        for g in gravity_candidates(pre.gravity, res.measured_gravity)
    ]
    measured = res.measured_gravity
    g_set = np.asarray(pre.gravity)
    cos = -1.0 if measured is None else float(measured @ g_set) / float(g_set @ g_set)
    first = cos < np.cos(np.radians(_GRAVITY_FIRST))
    for trial in [*gravities, *frames] if first else [*frames, *gravities]:
        try:
            again = _identify_pass(
                path, trial.settings, pose_topic, res.wrench_topic, robot, None, trial.turn
            )
        except (RecordingError, bag.BagError, ValueError):
            continue
        f = again.estimate.fit if again.estimate is not None else None
        if f is not None and f.ok:
            named = est.fit.without('gravity').with_warning(
                trial.cause, trial.says(f.residual_ratio)
            )
            res.estimate = replace(est, fit=named)
            return


def _frame_trial(what: str, settings: PipelineSettings, turn: NDArray | None, head: str) -> _Trial:
    return _Trial(
        'frame', settings, turn,
        lambda ratio: (
            f'{head}; {what} it fits ({ratio:.1f}x): the wrench is not in B '
            "(check --wrench-frame, --body-frame and the sensor's mounting)"
        ),
    )  # fmt: skip


def _gravity_trial(
    gravity: NDArray[np.float64], settings: PipelineSettings, head: str, where: str
) -> _Trial:
    pre = settings.preprocess
    g = (float(gravity[0]), float(gravity[1]), float(gravity[2]))
    return _Trial(
        'gravity', replace(settings, preprocess=replace(pre, gravity=g)), None,
        lambda ratio: (
            f'{head}; gravity: the data fit --gravity {format_vector(g)} (residual ratio '
            f'{ratio:.2f}), not the {format_vector(pre.gravity)} set{where}'
        ),
    )  # fmt: skip


def _identify_pass(
    path: str,
    settings: PipelineSettings,
    pose_topic: str | None,
    wrench_topic: str | None,
    robot: RobotInput | None,
    progress: Callable[[int, int], None] | None,
    turn: NDArray | None = None,
) -> Identification:
    """One read of the bag; ``turn`` (3, 3): the wrench's axes turned by it first (a
    diagnosis of the frame)."""
    if robot is not None:
        return _identify_robot(path, settings, robot, wrench_topic=wrench_topic,
                               progress=progress)  # fmt: skip
    with bag.Bag(path) as opened:
        topics = opened.topics
        try:
            pose_topic = pick_topic(topics, bag.POSE_TYPE, pose_topic, 'pose')
        except RecordingError as err:
            raise RecordingError(f'{err}{_robot_hint(topics)}') from None
        wrench_topic = pick_topic(topics, bag.WRENCH_TYPE, wrench_topic, 'wrench')
        total = sum(t.count for t in topics if t.name in (pose_topic, wrench_topic))
        # offline there is no state file: the recording is the state
        identifier = Identifier(replace(settings, state_file=''))
        history: list[Estimate] = []
        warnings: list[str] = []
        frames_checked = False
        wrench_frame_id = ''
        done = 0
        for chunk in opened.iter_chunks(pose_topic=pose_topic, wrench_topic=wrench_topic):
            p, w = chunk.pose, chunk.wrench
            if not frames_checked and len(p) and len(w):
                frames_checked = True
                wrench_frame_id = w.frame_id
                warning = _frame_warning(p.frame_id, w.frame_id, settings.preprocess.wrench_frame)
                if warning:
                    warnings.append(warning)
            wrench: bag.WrenchArrays | WrenchBatch = w
            if turn is not None:
                wrench = WrenchBatch(w.stamps, w.forces @ turn.T, w.torques @ turn.T)
            history += identifier.push(p, wrench)
            done += len(p) + len(w)
            if progress is not None:
                progress(done, total)
        final = identifier.flush(cold=True)
        salvaged = opened.salvaged
        truth = _truth(opened)
    if settings.window is not None and final is not None:
        history.append(final)
    gaps = identifier.gaps
    warnings += [g.describe(name) for name, g in gaps.items() if g.warn]
    sums = identifier.estimator.sums
    return Identification(
        estimate=final,
        samples=sums.count,
        duration=sums.duration,
        rejected={k: v for k, v in sorted(identifier.rejected.items()) if v},
        events={k: v for k, v in sorted(identifier.events.items()) if v},
        messages=identifier.received,
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        settings=settings,
        history=history,
        truth=truth,
        warnings=warnings,
        wrench_frame_id=wrench_frame_id,
        salvaged=salvaged,
        estimator=identifier.estimator,
        segments=_segments(identifier, final),
        gaps=gaps,
        measured_gravity=identifier.measured_gravity(),
        lowpass=_lowpass(identifier),
        longest_run=identifier.longest_run,
    )


def _lowpass(identifier: Identifier) -> tuple[int, float]:
    f = identifier.lowpass
    return (0, 0.0) if f is None else (int(f[0].size), float(f[1]))


def no_samples_error(res: Identification) -> RecordingError:
    """The error of a recording that gave no usable sample, saying why in one line: the
    low-pass longer than every unbroken run of samples (with the smallest cutoff that leaves
    enough of them), or the messages read and the causes of their rejection."""
    damaged = f'; bag damaged: {res.salvaged.reason}' if res.salvaged is not None else ''
    taps, rate = res.lowpass
    if taps and 0 < res.longest_run < taps:
        cutoff = smallest_cutoff(res.longest_run, rate, MIN_SAMPLES)
        fix = (
            f'the smallest cutoff that works here is {cutoff:g} Hz'
            if cutoff < float('inf')
            else 'no filter fits in it (--cutoff 0: none, for noise-free data)'
        )
        return RecordingError(
            f'no usable samples: the low-pass filter of --cutoff '
            f'{res.settings.preprocess.cutoff:g} Hz spans {taps / rate:.1f} s of poses at '
            f'{rate:.0f} Hz, more than the recording allows (its longest unbroken run of '
            f'samples: {res.longest_run / rate:.1f} s); {fix}{damaged}'
        )
    causes = ', '.join(f'{k} {v}' for k, v in res.rejected.items()) or 'none'
    return RecordingError(
        f'no usable samples: {res.messages[0]} pose and {res.messages[1]} wrench '
        f'messages, none aligned (rejected: {causes}){damaged}'
    )


def _segments(identifier: Identifier, final: Estimate | None) -> list[Segment]:
    """The closed segments and the last one (whose estimate is ``final``)."""
    out = list(identifier.segments)
    if final is not None and identifier.segment_start is not None:
        out.append(Segment(identifier.segment_start, final.stamp, final))
    return out


def bag_sums(
    path: str,
    settings: PipelineSettings = OFFLINE,
    *,
    pose_topic: str | None = None,
    wrench_topic: str | None = None,
    robot: RobotInput | None = None,
) -> dict[str, NDArray]:
    """The work of one bag of a fleet: :func:`identify_bag` (without windows: one estimate
    at the end; ``robot``: the poses from a robot stack), returned as plain arrays that
    pickle anywhere.

    The arrays are the estimator's state (:meth:`~fayet_ros.core.estimator.Estimator.to_arrays`:
    the running sums, the uncertainty's block scores and block being filled at each block
    length, the bag's own estimate and force weight), restored by ``Estimator.load_arrays``
    and added across bags by ``Estimator.merge``, and the counters ``messages`` (pose,
    wrench) read, ``rejected`` (input samples, all causes), ``warnings`` (str, one per
    line for the user: the frame check, what the read of a damaged bag salvaged) and
    ``salvaged`` (str: reason, messages read, bytes skipped, chunks lost; empty when intact),
    and what ``fayet_identify`` would judge of the bag alone: ``fit_ok`` (bool, empty when
    the fit could not be judged), ``fit_ratio``, ``fit_warnings`` (str) and ``identified``
    (bool, one per part of :data:`~fayet_ros.pipeline.identifier.PARTS`). The
    scores' lag-1 products are folded in
    (:meth:`~fayet_ros.core.estimator.Estimator.fold_scores`: the same covariance; their Y0
    symmetric, Y1 zero). Never the samples: the size does not grow with the recording's
    length (the 544 x 544 score products of the 16 unknowns at up to three block lengths:
    14 MB as arrays, a quarter of it without the zeros and the lower triangles; a long
    recording keeps fewer lengths). A bag without one usable sample is a
    :class:`RecordingError`; the bag layer's errors are ``BagError``.
    """
    res = identify_bag(
        path,
        replace(settings, window=None),
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        robot=robot,
    )
    warnings = list(res.warnings)
    if res.salvaged is not None:
        warnings.append(res.salvaged.warning())
    if res.samples == 0 or res.estimator is None:
        raise no_samples_error(res)
    res.estimator.fold_scores()
    est = res.estimate
    fit = est.fit if est is not None else None
    identified = est.identified if est is not None else dict.fromkeys(PARTS, False)
    return {
        **res.estimator.to_arrays(),
        'fit_ok': np.array([] if fit is None else [fit.ok], dtype=bool),
        'fit_ratio': np.array([] if fit is None else [fit.residual_ratio], dtype=np.float64),
        'fit_warnings': np.array([] if fit is None else list(fit.warnings), dtype=str),
        'identified': np.array([identified[p] for p in PARTS], dtype=bool),
        'messages': np.array(res.messages, dtype=np.int64),
        'rejected': np.array(sum(res.rejected.values()), dtype=np.int64),
        'warnings': np.array(warnings, dtype=str),
        # what the read of a damaged bag salvaged (empty: the bag was intact); text, so it
        # travels beside the numbers, as the warnings do
        'salvaged': np.array(
            []
            if res.salvaged is None
            else [
                res.salvaged.reason,
                res.salvaged.messages,
                res.salvaged.bytes_skipped,
                res.salvaged.chunks_lost,
            ],
            dtype=str,
        ),
    }


def write_recording(rec: Recording, path: str, *, storage: str = 'mcap') -> None:
    """Write a simulated :class:`fayet_ros.sim.recording.Recording` as a rosbag2: ``/pose``,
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


def _robot_hint(topics: list[bag.TopicInfo]) -> str:
    """What to try when a bag has no pose topic but a robot stack's."""
    joints = [t.name for t in topics if t.msgtype == 'sensor_msgs/msg/JointState']
    if joints:
        return f'; the bag has joint states: try --joint-states {joints[0]}'
    if any(t.name in ('/tf', '/tf_static') for t in topics):
        return '; the bag has /tf: try --tf'
    return ''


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
        body = self.robot.body_frame or sensor
        if not body:
            raise RecordingError(
                'the wrench messages have no header.frame_id: give the body frame with '
                '--body-frame'
            )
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
        body = self.robot.body_frame or sensor
        if not body:
            raise RecordingError(
                'the wrench messages have no header.frame_id: give the body frame with '
                '--body-frame'
            )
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


def _identify_robot(
    path: str,
    settings: PipelineSettings,
    robot: RobotInput,
    *,
    wrench_topic: str | None,
    progress: Callable[[int, int], None] | None,
) -> Identification:
    from fayet_ros import bag

    with bag.Bag(path) as opened:
        topics = opened.topics
        wrench_topic = pick_topic(topics, bag.WRENCH_TYPE, wrench_topic, 'wrench')
        truth_record = opened.read_inertia(topic=TRUTH_TOPIC)
    if robot.joint_states is not None:
        pick_topic(topics, bag.JOINT_STATE_TYPE, robot.joint_states, 'joint-states')
        model, urdf = _robot_model(path, robot)
        source: _JointStateSource | _TfSource = _JointStateSource(model, robot, urdf)
        pose_topic = robot.joint_states
    else:
        source = _TfSource(robot)
        pose_topic = bag.TF_TOPIC
    read = {wrench_topic, pose_topic, bag.TF_STATIC_TOPIC if robot.tf else ''}
    total = sum(t.count for t in topics if t.name in read)
    identifier = Identifier(replace(settings, state_file=''))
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
            # B defaults to the wrench's frame: the source starts with the first wrench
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
    tail = source.finish()
    if transform is None and source.poses is not None:
        transform = source.poses.wrench
    history += identifier.push(tail, None)
    for cause, n in counts.items():
        identifier.count_rejected(cause, n)
    final = identifier.flush(cold=True)
    info = source.info()
    truth = None
    if truth_record is not None:
        truth = InertialParameters(truth_record.mass, truth_record.com, truth_record.inertia)
        frame = truth_record.frame_id
        if frame and frame != info.body_frame:
            X = source.fixed(info.body_frame, frame)  # X_B_truth
            truth = None if X is None else truth.transformed(X[:3, :3], X[:3, 3])
    if final is not None:
        final = _in_sensor_axes(final, info.wrench_transform)
        history = [_in_sensor_axes(e, info.wrench_transform) for e in history]
        if settings.window is not None:
            history.append(final)
    warnings = [f'robot description: {note}' for note in info.notes if 'mimic' in note]
    gaps = identifier.gaps
    warnings += [g.describe(name) for name, g in gaps.items() if g.warn]
    sums = identifier.estimator.sums
    return Identification(
        estimate=final,
        samples=sums.count,
        duration=sums.duration,
        rejected={k: v for k, v in sorted(identifier.rejected.items()) if v},
        events={k: v for k, v in sorted(identifier.events.items()) if v},
        messages=identifier.received,
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        settings=settings,
        history=history,
        truth=truth,
        warnings=warnings,
        source=info,
        wrench_frame_id=info.sensor_frame,
        salvaged=chunks.salvaged,
        estimator=identifier.estimator,
        segments=_segments(identifier, final),
        gaps=gaps,
        measured_gravity=identifier.measured_gravity(),
        lowpass=_lowpass(identifier),
        longest_run=identifier.longest_run,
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


def _truth(opened: bag.Bag) -> InertialParameters | None:
    rec = opened.read_inertia(topic=TRUTH_TOPIC)
    if rec is None:
        return None
    return InertialParameters(rec.mass, rec.com, rec.inertia)
