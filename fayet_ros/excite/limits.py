"""A robot's joint limits and the dense check of a motion against them at every instant
(between samples too: bounds of what a smooth function does between two samples), the
reach of each joint over B's origin. Numpy only; no ROS."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.excite.information import DesignError
from fayet_ros.robot.model import Chain

__all__ = ['Limits', 'LimitCheck', 'Sampled', 'check_limits', 'reach']


@dataclass(frozen=True)
class Limits:
    """Per joint of the chain (k,): position bounds ``lower``, ``upper``, speed ``velocity``,
    ``acceleration``; ``min_height``: B's origin above W's z = 0 [m] (None: no bound)."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    min_height: float | None = None

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, k), dtype=np.float64) for k in
                  ('lower', 'upper', 'velocity', 'acceleration')]  # fmt: skip
        k = arrays[0].shape
        if any(a.shape != k or a.ndim != 1 for a in arrays):
            raise DesignError(
                f'expected limits of one shape (k,), got {[a.shape for a in arrays]}'
            )
        if np.any(arrays[0] > arrays[1]):
            raise DesignError('expected lower <= upper for every joint')
        if np.any(~(arrays[2] > 0)) or np.any(~(arrays[3] > 0)):
            raise DesignError('expected velocity and acceleration limits > 0 for every joint')
        for name, a in zip(('lower', 'upper', 'velocity', 'acceleration'), arrays, strict=True):
            object.__setattr__(self, name, a)


# ------------------------------------------------------------------------------- limits
def reach(chain: Chain) -> NDArray[np.float64]:
    """``ρ_j`` (k,): a bound on the distance from each actuated joint's axis to B's origin at
    any configuration (the lengths of the joint origins between them, and the strokes of
    the prismatic joints between them), taken over the moving joints that follow each."""

    def stroke(joint: object) -> float:
        lim = getattr(joint, 'limit', None)
        if lim is None or lim.lower is None or lim.upper is None:
            return 0.0
        return max(abs(lim.lower), abs(lim.upper))

    # the path from W to B as (joint, its origin's length) in the order met from W
    path = [*reversed(chain.up), *chain.down]
    lengths = []
    for i, joint in enumerate(path):
        part_up = i < len(chain.up)
        length = float(np.linalg.norm(joint.origin[:3, 3]))
        lengths.append((joint, length, part_up))
    column = {name: i for i, name in enumerate(chain.actuated)}
    rho = np.zeros(len(chain.actuated))
    for i, (joint, _, part_up) in enumerate(lengths):
        if not joint.moving:
            continue
        # from joint i's frame to B: its own origin when crossed from the child side, then
        # every joint after it on the path
        after = lengths[i:] if part_up else lengths[i + 1 :]
        r = sum(length for _, length, _ in after)
        r += sum(stroke(j) for j, _, _ in lengths[i + 1 :] if j.type == 'prismatic')
        col = column[joint.mimic[0] if joint.mimic else joint.name]
        rho[col] = max(rho[col], r)
    return rho


def lowest_height(
    chain: Chain, q: NDArray[np.float64], limits: Limits, h: float
) -> tuple[float, float]:
    """The lowest height of B's origin that samples ``q`` (n, k), ``h`` s apart, allow at
    any instant between them, and the margin taken off the lowest sample for that."""
    z = chain.transforms(q)[:, 2, 3]
    pad = h / 2 * float(reach(chain) @ limits.velocity)  # |ż| <= Σ ρ_j V_j
    return float(z.min()) - pad, pad


class Sampled(Protocol):
    """A joint motion: ``duration`` [s] and ``sample(t, order) -> [q, qd, ...]``."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: ArrayLike, order: int = 2) -> list[NDArray[np.float64]]: ...


@dataclass(frozen=True)
class LimitCheck:
    """What a dense check of a motion found: per joint (k,) the largest ``position`` above
    ``lower`` and ``upper`` as (min, max) of q, peak ``velocity`` and ``acceleration``; the
    lowest ``height`` of B's origin; the ``margins`` added between samples (velocity,
    acceleration, position (k,), height); ``violations``: one line per limit broken (empty:
    every limit holds at every instant)."""

    q_min: NDArray[np.float64]
    q_max: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    height: float
    margins: dict[str, NDArray[np.float64] | float]
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations


def check_limits(
    chain: Chain,
    motion: Sampled,
    limits: Limits,
    *,
    rate: float = 1000.0,
    derivative_bounds: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    names: tuple[str, ...] | None = None,
) -> LimitCheck:
    """Check ``motion`` against ``limits`` at every instant: sampled at ``rate``, plus what
    a function can do between samples h apart — at most ``h²/8 max|f''|`` above the larger of
    its two samples (the error of linear interpolation) for q, qd and qdd, with
    ``derivative_bounds`` = bounds (k,) of the jerk and the snap over the whole motion (the
    acceleration limit bounds q''; None: from the samples' own differences, times 2), and
    ``h/2 · Σ_j ρ_j V_j`` (the speed bound of B's origin, :func:`reach`) below the lowest
    sampled height."""
    names = names or chain.actuated
    n = int(np.ceil(motion.duration * rate)) + 1
    t = np.linspace(0.0, motion.duration, n)
    h = t[1] - t[0] if n > 1 else 0.0
    q, qd, qdd = motion.sample(t, 2)
    if derivative_bounds is None:
        jerk = 2 * np.abs(np.diff(qdd, axis=0)).max(axis=0) / max(h, 1e-12)
        snap = 2 * np.abs(np.diff(qdd, 2, axis=0)).max(axis=0) / max(h * h, 1e-24)
    else:
        jerk, snap = derivative_bounds
    pad_q = h * h / 8 * limits.acceleration
    pad_v = h * h / 8 * jerk
    pad_a = h * h / 8 * snap
    q_min, q_max = q.min(axis=0) - pad_q, q.max(axis=0) + pad_q
    v_peak = np.abs(qd).max(axis=0) + pad_v
    a_peak = np.abs(qdd).max(axis=0) + pad_a
    lowest, pad_z = lowest_height(chain, q, limits, h)
    bad = []
    for i, name in enumerate(names):
        if q_min[i] < limits.lower[i]:
            bad.append(f'{name}: position {q_min[i]:.4f} below {limits.lower[i]:.4f} rad')
        if q_max[i] > limits.upper[i]:
            bad.append(f'{name}: position {q_max[i]:.4f} above {limits.upper[i]:.4f} rad')
        if v_peak[i] > limits.velocity[i]:
            bad.append(f'{name}: speed {v_peak[i]:.4f} above {limits.velocity[i]:.4f} rad/s')
        if a_peak[i] > limits.acceleration[i]:
            bad.append(
                f'{name}: acceleration {a_peak[i]:.4f} above {limits.acceleration[i]:.4f} rad/s^2'
            )
    if limits.min_height is not None and lowest < limits.min_height:
        bad.append(f'{chain.tip}: {lowest:.4f} m above {chain.base}, below {limits.min_height} m')
    for end, row in (('start', 0), ('end', -1)):
        if np.abs(qd[row]).max() > 1e-9 or np.abs(qdd[row]).max() > 1e-9:
            bad.append(f'not at rest at the {end}')
    return LimitCheck(q_min, q_max, v_peak, a_peak, lowest,
                      {'position': pad_q, 'velocity': pad_v, 'acceleration': pad_a,
                       'height': pad_z}, bad)  # fmt: skip
