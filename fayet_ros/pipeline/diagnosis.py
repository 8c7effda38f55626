"""A failed fit that the sums cannot explain, diagnosed: the bag read again with the wrench's
frame, the sensor's axes or gravity changed, and the first reading that fits named in the
fit's warnings (docs/method.md §3.16). Only on a failed fit, so a good recording never pays
for it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fayet_ros import bag
from fayet_ros.core.fit import Fit
from fayet_ros.core.gravity import earth_gravity, format_vector, gravity_candidates
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.identification import (
    Identification,
    RecordingError,
)

__all__ = ['unexplained', 'diagnose']


def unexplained(fit: Fit, settings: PipelineSettings) -> bool:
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


def diagnose(
    res: Identification,
    settings: PipelineSettings,
    read_again: Callable[[PipelineSettings, NDArray | None], Identification],
    *,
    pose_topic: bool,
) -> None:
    """The fit failed and the sums name no cause: read the bag again with the wrench in the
    other frame (world <-> body), with the sensor's axes turned the usual ways (poses from a
    PoseStamped topic: ``pose_topic``), and with gravity along the candidates of
    :func:`~fayet_ros.core.gravity.gravity_candidates`; the first that fits is named in the
    fit's warnings (docs/method.md §3.16; a suspect of gravity it settles is dropped). The
    trials start from the settings given (an offset learnt from a misfit is no guide).
    ``read_again(settings, turn)`` reads the bag with the wrench's axes turned by ``turn``."""
    est = res.estimate
    assert est is not None and est.fit is not None
    for trial in _trials(res, settings, est.fit.residual_ratio, pose_topic=pose_topic):
        try:
            again = read_again(trial.settings, trial.turn)
        except (RecordingError, bag.BagError, ValueError):
            continue
        f = again.estimate.fit if again.estimate is not None else None
        if f is not None and f.ok:
            named = est.fit.without('gravity').with_warning(
                trial.cause, trial.says(f.residual_ratio)
            )
            res.estimate = replace(est, fit=named)
            return


def _trials(
    res: Identification, settings: PipelineSettings, ratio: float, *, pose_topic: bool
) -> list[_Trial]:
    """The readings to try, in order: the gravity candidates first when the measured
    gravity is far from the one set, else the frames first; ``ratio``: the failed fit's."""
    base = replace(settings, window=None)
    pre = base.preprocess
    head = f'the fit is {ratio:.0f}x the noise'
    frames: list[_Trial] = []
    if pose_topic:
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
    return [*gravities, *frames] if first else [*frames, *gravities]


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
