"""Offline identification of a recording: a bag's messages through the pipeline.

:func:`identify_bag` streams the pose and wrench topics of a rosbag2 (read by
:mod:`fayet_ros.bag.reader`) through one :class:`~fayet_ros.pipeline.identifier.Identifier`
and returns an :class:`~fayet_ros.pipeline.identification.Identification`: the final
estimate, the counters, and with a window the estimate over time. ``fayet_identify`` prints
it (:mod:`fayet_ros.report.table`).

:func:`bag_sums` is the per-bag work of ``fayet_fleet``: the same identification, returned
as the estimator's state in plain arrays (running sums, block scores, estimate, counters;
never the samples), which :meth:`fayet_ros.core.estimator.Estimator.merge` adds across the bags
of one payload.

Errors a user can mend (no such topic, two candidate topics) are
:class:`~fayet_ros.pipeline.identification.RecordingError`;
the bag layer's are :class:`fayet_ros.bag.reader.BagError`.

The poses come from the bag's PoseStamped topic or, as a robot stack provides them, from the
joint states or /tf (:mod:`fayet_ros.pipeline.robot_input`). A fit that fails for no cause
the sums can name is diagnosed by reading the bag again (:mod:`fayet_ros.pipeline.diagnosis`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.diagnosis import (
    diagnose,
    unexplained,
)
from fayet_ros.pipeline.estimate import MIN_SAMPLES, PARTS, Estimate
from fayet_ros.pipeline.identification import (
    TRUTH_TOPIC,
    Identification,
    RecordingError,
    identification,
    pick_topic,
)
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.batches import WrenchBatch
from fayet_ros.preprocess.stages.fir import smallest_cutoff

if TYPE_CHECKING:
    from fayet_ros.pipeline.robot_input import RobotInput

__all__ = ['OFFLINE', 'identify_bag', 'no_samples_error', 'bag_sums']


#: Offline: one estimate at the end, from however little data there is; the defaults of
#: fayet_identify (a body-frame wrench, its offset estimated).
OFFLINE = PipelineSettings(
    window=None, min_duration=0.0, estimator=EstimatorSettings(bias=True), on_change='warn'
)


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
    if fit is not None and not fit.ok and unexplained(fit, settings):

        def read_again(trial: PipelineSettings, turn: NDArray | None) -> Identification:
            return _identify_pass(path, trial, pose_topic, res.wrench_topic, robot, None, turn)

        diagnose(res, settings, read_again, pose_topic=robot is None)
    return res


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
        from fayet_ros.pipeline.robot_input import identify_robot  # only for a robot's poses

        return identify_robot(path, settings, robot, wrench_topic=wrench_topic, progress=progress)
    with bag.Bag(path) as opened:
        topics = opened.topics
        pose_topic, wrench_topic = _topics(topics, pose_topic, wrench_topic)
        total = sum(t.count for t in topics if t.name in (pose_topic, wrench_topic))
        # offline there is no state file: the recording is the state
        identifier = Identifier(replace(settings, state_file=''))
        history, warnings, wrench_frame_id = _stream(
            opened, identifier, pose_topic, wrench_topic, turn, total, progress
        )
        final = identifier.flush(cold=True)
        salvaged = opened.salvaged
        truth = _truth(opened)
    if settings.window is not None and final is not None:
        history.append(final)
    return identification(
        identifier,
        final,
        warnings=warnings,
        pose_topic=pose_topic,
        wrench_topic=wrench_topic,
        settings=settings,
        history=history,
        truth=truth,
        wrench_frame_id=wrench_frame_id,
        salvaged=salvaged,
    )


def _topics(
    topics: list[bag.TopicInfo], pose_topic: str | None, wrench_topic: str | None
) -> tuple[str, str]:
    """The pose and wrench topics to read (a bag without poses: what to try instead)."""
    try:
        pose_topic = pick_topic(topics, bag.POSE_TYPE, pose_topic, 'pose')
    except RecordingError as err:
        raise RecordingError(f'{err}{_robot_hint(topics)}') from None
    return pose_topic, pick_topic(topics, bag.WRENCH_TYPE, wrench_topic, 'wrench')


def _stream(
    opened: bag.Bag,
    identifier: Identifier,
    pose_topic: str,
    wrench_topic: str,
    turn: NDArray | None,
    total: int,
    progress: Callable[[int, int], None] | None,
) -> tuple[list[Estimate], list[str], str]:
    """The bag's chunks into ``identifier`` (the wrench's axes turned by ``turn``), with
    ``progress(done, total)`` after each; the estimates of the windows, the frame check's
    warning and the wrench's frame_id."""
    wrench_frame = identifier.settings.preprocess.wrench_frame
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
            warning = _frame_warning(p.frame_id, w.frame_id, wrench_frame)
            if warning:
                warnings.append(warning)
        wrench: bag.WrenchArrays | WrenchBatch = w
        if turn is not None:
            wrench = WrenchBatch(w.stamps, w.forces @ turn.T, w.torques @ turn.T)
        history += identifier.push(p, wrench)
        done += len(p) + len(w)
        if progress is not None:
            progress(done, total)
    return history, warnings, wrench_frame_id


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
    (bool, one per part of :data:`~fayet_ros.pipeline.estimate.PARTS`). The scores' lag-1
    products are folded in (:meth:`~fayet_ros.core.estimator.Estimator.fold_scores`: the
    same covariance; their Y0 symmetric, Y1 zero). Never the samples: the size does not grow
    with the recording's length. A bag without one usable sample is a
    :class:`~fayet_ros.pipeline.identification.RecordingError`; the bag layer's errors are
    ``BagError``.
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


def _robot_hint(topics: list[bag.TopicInfo]) -> str:
    """What to try when a bag has no pose topic but a robot stack's."""
    joints = [t.name for t in topics if t.msgtype == 'sensor_msgs/msg/JointState']
    if joints:
        return f'; the bag has joint states: try --joint-states {joints[0]}'
    if any(t.name in ('/tf', '/tf_static') for t in topics):
        return '; the bag has /tf: try --tf'
    return ''


def _truth(opened: bag.Bag) -> InertialParameters | None:
    rec = opened.read_inertia(topic=TRUTH_TOPIC)
    if rec is None:
        return None
    return InertialParameters(rec.mass, rec.com, rec.inertia)
