"""What an offline identification returns (:class:`Identification`), how it names the topics
it reads, and the error of a recording that cannot be identified as asked."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.core.estimator import Estimator
from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import Estimate, Segment
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.stages.gaps import Gaps

__all__ = [
    'TRUTH_TOPIC',
    'RecordingError',
    'PoseSourceInfo',
    'Identification',
    'pick_topic',
    'identification',
]


TRUTH_TOPIC = '/ground_truth/inertia'


class RecordingError(Exception):
    """The recording cannot be identified as asked (a topic missing, ambiguous, mistyped)."""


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

    ``estimate``: the final :class:`~fayet_ros.pipeline.estimate.Estimate` (None when no solve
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


def _lowpass(identifier: Identifier) -> tuple[int, float]:
    f = identifier.lowpass
    return (0, 0.0) if f is None else (int(f[0].size), float(f[1]))


def _segments(identifier: Identifier, final: Estimate | None) -> list[Segment]:
    """The closed segments and the last one (whose estimate is ``final``)."""
    out = list(identifier.segments)
    if final is not None and identifier.segment_start is not None:
        out.append(Segment(identifier.segment_start, final.stamp, final))
    return out


def identification(
    identifier: Identifier,
    final: Estimate | None,
    *,
    warnings: list[str],
    **read: Any,
) -> Identification:
    """The :class:`Identification` of one read of a bag through ``identifier``, whose last
    estimate is ``final``: its counters, segments and filter, and ``warnings`` followed by
    the stamps' gaps worth a warning; ``read``: the fields the read itself knows (topics,
    settings, history, truth, source...)."""
    gaps = identifier.gaps
    sums = identifier.estimator.sums
    return Identification(
        estimate=final,
        samples=sums.count,
        duration=sums.duration,
        rejected={k: v for k, v in sorted(identifier.rejected.items()) if v},
        events={k: v for k, v in sorted(identifier.events.items()) if v},
        messages=identifier.received,
        warnings=warnings + [g.describe(name) for name, g in gaps.items() if g.warn],
        estimator=identifier.estimator,
        segments=_segments(identifier, final),
        gaps=gaps,
        measured_gravity=identifier.measured_gravity(),
        lowpass=_lowpass(identifier),
        longest_run=identifier.longest_run,
        **read,
    )
