"""Static poses for mass, COM and the sensor offset (what ft_calib and UR's wizard do): N
configurations that spread gravity's direction over the sensor's sphere, joined by smooth
rest-to-rest moves inside the limits.

Symbols (SI units; W the base frame, gravity in W; B the body frame):

- at rest the wrench on the payload is ``F = m u + b_F``, ``M = m c × u + b_M`` with
  ``u = -R^T gravity`` (gravity seen from B); unknowns ``(m, m c, b_F, b_M)`` (10), the
  inertia is not seen
- information of pose p (dwell ``S`` seconds): ``S f_w G_p^T diag(σ_M^-2, σ_F^-2) G_p``
  (as :mod:`fayet_ros.excite.information`), G_p the 6 x 10 regressor of the line above; the poses
  are chosen greedily, then improved by swaps, to maximise ``log det`` of their sum (the
  gravity directions spread as far over the sphere as the joints allow), from candidates
  drawn within the position limits whose straight move from the start stays above the
  minimum height
- a move from ``q_a`` to ``q_b`` in ``T`` seconds: ``q = q_a + Δ p(s)``, ``s = t / T``,
  ``p(s) = 10 s^3 - 15 s^4 + 6 s^5`` (at rest at both ends, zero acceleration there too);
  peaks ``|qd| = 1.875 |Δ| / T``, ``|qdd| = 5.7735 |Δ| / T^2``, ``|qddd| = 60 |Δ| / T^3``,
  ``|q''''| = 360 |Δ| / T^4``; T is the shortest that keeps every joint within its speed and
  acceleration limits

Numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.excite.information import GRAVITY, DesignError, WrenchNoise
from fayet_ros.excite.limits import Limits
from fayet_ros.robot.model import Chain

__all__ = ['StaticMotion', 'static_poses', 'static_motion']

_PEAK_V, _PEAK_A, _PEAK_J, _PEAK_S = 1.875, 10.0 / np.sqrt(3.0), 60.0, 360.0


def _quintic(s: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """``p(s)`` and its derivatives in s (module docstring)."""
    if order == 0:
        return s**3 * (10 - 15 * s + 6 * s * s)
    if order == 1:
        return 30 * s * s * (1 - s) ** 2
    if order == 2:
        return 60 * s * (1 - s) * (1 - 2 * s)
    if order == 3:
        return 60 - 360 * s + 360 * s * s
    return -360 + 720 * s


@dataclass(frozen=True, eq=False)
class StaticMotion:
    """Waypoints ``poses`` (m, k) with the start first and last, the moves' lengths
    ``moves`` (m - 1,) [s] and the dwell after each move ``dwells`` (m - 1,) [s] (0 after the
    last)."""

    poses: NDArray[np.float64]
    moves: NDArray[np.float64]
    dwells: NDArray[np.float64]

    @property
    def duration(self) -> float:
        return float(self.moves.sum() + self.dwells.sum())

    @property
    def start(self) -> NDArray[np.float64]:
        return self.poses[0]

    def _segments(self) -> NDArray[np.float64]:
        """Start time of each move (m - 1,)."""
        return np.concatenate([[0.0], np.cumsum(self.moves + self.dwells)[:-1]])

    def sample(self, t: ArrayLike, order: int = 2) -> list[NDArray[np.float64]]:
        """``[q, qd, ...]`` (n, k) up to the ``order``-th derivative at times ``t``."""
        t = np.asarray(t, dtype=np.float64)
        begins = self._segments()
        i = np.clip(np.searchsorted(begins, t, side='right') - 1, 0, len(self.moves) - 1)
        T = self.moves[i]
        s = np.clip((t - begins[i]) / T, 0.0, 1.0)
        moving = ((t - begins[i]) >= 0) & ((t - begins[i]) <= T)
        delta = self.poses[i + 1] - self.poses[i]
        out = [self.poses[i] + delta * _quintic(s, 0)[:, None]]
        for d in range(1, order + 1):
            rate = np.where(moving, _quintic(s, d) / T**d, 0.0)
            out.append(delta * rate[:, None])
        return out

    def derivative_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Bounds (k,) of the jerk and the snap over the whole motion."""
        delta = np.abs(np.diff(self.poses, axis=0))
        T = self.moves[:, None]
        return (_PEAK_J * delta / T**3).max(axis=0), (_PEAK_S * delta / T**4).max(axis=0)


def _move_time(delta: NDArray[np.float64], limits: Limits) -> float:
    """The shortest move of ``delta`` (k,) within the speed and acceleration limits."""
    d = np.abs(delta)
    t = np.maximum(_PEAK_V * d / limits.velocity, np.sqrt(_PEAK_A * d / limits.acceleration))
    return max(float(t.max()) * 1.001, 0.1)


def _static_rows(
    chain: Chain, q: NDArray[np.float64], gravity: NDArray[np.float64]
) -> NDArray[np.float64]:
    """G (n, 6, 10) at rest (module docstring): rows torque, force; columns m, m c, b_F, b_M."""
    R = chain.transforms(q)[:, :3, :3]
    u = -np.einsum('nji,j->ni', R, gravity)  # -R^T gravity
    n = q.shape[0]
    G = np.zeros((n, 6, 10))
    G[:, 3:, 0] = u  # F = m u
    # M = (m c) × u = -u × (m c)
    G[:, 0, 2], G[:, 0, 3] = u[:, 2], -u[:, 1]
    G[:, 1, 1], G[:, 1, 3] = -u[:, 2], u[:, 0]
    G[:, 2, 1], G[:, 2, 2] = u[:, 1], -u[:, 0]
    G[:, 3:, 4:7] = np.eye(3)
    G[:, :3, 7:10] = np.eye(3)
    return G


def _above(chain: Chain, a: NDArray, b: NDArray, min_height: float | None, rate: int) -> bool:
    """The straight joint-space move from a to b keeps B's origin above ``min_height``
    (sampled; :func:`fayet_ros.excite.limits.check_limits` checks the final motion)."""
    if min_height is None:
        return True
    s = np.linspace(0.0, 1.0, rate)[:, None]
    z = chain.transforms(a + (b - a) * s)[:, 2, 3]
    return bool(z.min() >= min_height)


def static_poses(
    chain: Chain,
    start: ArrayLike,
    limits: Limits,
    count: int,
    *,
    noise: WrenchNoise | None = None,
    gravity: ArrayLike = GRAVITY,
    candidates: int = 3000,
    seed: int = 1,
) -> NDArray[np.float64]:
    """``count`` configurations (count, k) within ``limits`` (module docstring) for the
    wrench ``noise`` (default :class:`WrenchNoise`'s)."""
    noise = WrenchNoise() if noise is None else noise
    if count < 3:
        raise DesignError(f'expected --static N >= 3 (gravity in 3 directions), got {count}')
    start = np.asarray(start, dtype=np.float64)
    g = np.asarray(gravity, dtype=np.float64)
    rng = np.random.default_rng(seed)
    Q = rng.uniform(limits.lower, limits.upper, (candidates, start.size))
    ok = [i for i in range(candidates) if _above(chain, start, Q[i], limits.min_height, 20)]
    if len(ok) < count:
        raise DesignError(
            f'found {len(ok)} poses within the limits reachable from the start above '
            f'--min-height, fewer than --static {count}'
        )
    Q = Q[ok]
    G = _static_rows(chain, Q, g)
    A = np.einsum('nra,r,nrb->nab', G, noise.weights, G)  # each pose's information
    ridge = 1e-9 * np.trace(A.mean(axis=0)) * np.eye(10)

    def logdet(chosen: list[int]) -> float:
        return float(np.linalg.slogdet(A[chosen].sum(axis=0) + ridge)[1])

    chosen: list[int] = []
    for _ in range(count):  # greedy
        base = A[chosen].sum(axis=0) + ridge if chosen else ridge
        gains = np.linalg.slogdet(base[None] + A)[1]
        gains[chosen] = -np.inf
        chosen.append(int(np.argmax(gains)))
    best = logdet(chosen)
    for _ in range(3):  # swaps against a sample of the candidates
        improved = False
        for slot in range(count):
            others = chosen[:slot] + chosen[slot + 1 :]
            base = A[others].sum(axis=0) + ridge
            gains = np.linalg.slogdet(base[None] + A)[1]
            gains[others] = -np.inf
            j = int(np.argmax(gains))
            if gains[j] > best + 1e-9:
                chosen[slot], best, improved = j, float(gains[j]), True
        if not improved:
            break
    return Q[chosen]


def static_motion(
    chain: Chain,
    start: ArrayLike,
    poses: NDArray[np.float64],
    limits: Limits,
    *,
    dwell: float,
) -> StaticMotion:
    """The start, then each pose (nearest first) with a dwell of ``dwell`` s, then the start
    again; a move that would dip below the minimum height goes through the start instead."""
    if not dwell > 0:
        raise DesignError(f'expected --dwell > 0 s, got {dwell}')
    start = np.asarray(start, dtype=np.float64)
    left = list(range(poses.shape[0]))
    path = [start]
    dwells: list[float] = []
    while left:
        here = path[-1]
        # nearest in time: the move's length is what the robot spends
        j = min(left, key=lambda i: _move_time(poses[i] - here, limits))
        left.remove(j)
        if not _above(chain, here, poses[j], limits.min_height, 50):
            path.append(start)
            dwells.append(0.0)
        path.append(poses[j])
        dwells.append(dwell)
    path.append(start)
    dwells.append(0.0)
    P = np.array(path)
    moves = np.array([_move_time(b - a, limits) for a, b in zip(P[:-1], P[1:], strict=True)])
    return StaticMotion(P, moves, np.array(dwells))
