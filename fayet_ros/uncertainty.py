"""Uncertainty and excitation of the identification.

Symbols (``x = vech(H)``, the ten parameters; see :mod:`fayet_ros.estimator`):

- ``N_k, b_k``  normal matrix and vector of the data of block k (blocks of ``block`` seconds)
- ``g_k(x) = N_k x - b_k``  the block's score (gradient of its J): with x the true
  parameters, the g_k are zero-mean and, for blocks longer than the filter, nearly
  uncorrelated
- covariance (sandwich, with a lag-1 Newey–West term for the correlation of neighbouring
  blocks)::

      cov(x) = N^-1 M N^-1,   M = Σ_k g_k g_k^T + 1/2 Σ_k (g_k g_{k-1}^T + g_{k-1} g_k^T)

  It needs no noise model: filtering, unequal force and torque noise and pose noise all
  show in the scores. With k blocks, M is scaled by ``k / (k - 10)`` (as HC1 does for
  residuals); below 12 blocks there is no covariance (infinite standard deviations).
  ``M`` is quadratic in x (and in the force weight): the running sums keep its coefficients
  (see :class:`ScoreSums`), so memory is O(1) in recording length and x may be the final
  estimate.
- excitation: the normal matrix scaled to unit diagonal, ``Ns = D N D``; its condition number,
  and its eigenvectors of relative eigenvalue below ``1e-4`` are the parameter directions the
  motion does not excite.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fayet_ros.estimator import FayetSums
from fayet_ros.fayet import unvech, vech
from fayet_ros.inertia import InertialParameters

__all__ = [
    'ScoreSums',
    'Uncertainty',
    'PARAMETER_NAMES',
    'uncertainty',
    'weighted_normal_equations',
]

#: Names of the entries of vech(H) (upper triangle of H, row by row).
PARAMETER_NAMES = (
    'K_xx',
    'K_xy',
    'K_xz',
    'm*c_x',
    'K_yy',
    'K_yz',
    'm*c_y',
    'K_zz',
    'm*c_z',
    'm',
)
_GROUPS = {'mass': (9,), 'com': (3, 6, 8), 'inertia': (0, 1, 2, 4, 5, 7)}


@dataclass
class ScoreSums:
    """Running coefficients of the sandwich's middle matrix M (see the module docstring).

    Each block is kept as ``y_k = [vec N_T, vec N_F, b_T, b_F]`` (220 numbers): its normal
    equations split into the torque and force parts of J, so that the score of any force
    weight s, ``g_k = (N_T + s^2 N_F) x - (b_T + s^2 b_F)``, is linear in y_k. The sums
    ``Y0 = Σ y_k y_k^T`` and ``Y1 = Σ y_k y_{k-1}^T`` then give M for any x and s.
    """

    Y0: NDArray[np.float64] = field(default_factory=lambda: np.zeros((220, 220)))
    Y1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((220, 220)))
    blocks: int = 0
    last: NDArray[np.float64] | None = None

    def close_block(self, block: FayetSums) -> None:
        """Add a block of data (its own running sums)."""
        N1, b1 = weighted_normal_equations(block, 1.0)  # N_T + N_F
        N2, b2 = weighted_normal_equations(block, 2.0)  # N_T + 4 N_F
        N_F, b_F = (N2 - N1) / 3.0, (b2 - b1) / 3.0
        y = np.concatenate([(N1 - N_F).reshape(100), N_F.reshape(100), b1 - b_F, b_F])
        self.Y0 += np.outer(y, y)
        if self.last is not None:
            self.Y1 += np.outer(y, self.last)
        self.last = y
        self.blocks += 1

    def break_chain(self) -> None:
        """The next block does not follow the last one (a gap, a restart): no lag-1 term."""
        self.last = None

    def scaled(self, factor: float) -> ScoreSums:
        """Forgetting: scores scale with the data weight, their products with its square."""
        f = float(factor)
        last = None if self.last is None else self.last * f
        return ScoreSums(self.Y0 * f * f, self.Y1 * f * f, self.blocks, last)

    def middle(self, x: NDArray[np.float64], force_weight: float) -> NDArray[np.float64]:
        """``M = Σ g_k g_k^T + 1/2 Σ (g_k g_{k-1}^T + g_{k-1} g_k^T)`` at x and the weight."""
        s2 = float(force_weight) ** 2
        Kx = np.kron(np.eye(10), x[None, :])  # (10, 100): vec(N) -> N x
        G = np.concatenate([Kx, s2 * Kx, -np.eye(10), -s2 * np.eye(10)], axis=1)  # g = G y
        M1 = G @ self.Y1 @ G.T
        M = G @ self.Y0 @ G.T + 0.5 * (M1 + M1.T)
        return 0.5 * (M + M.T)

    def to_arrays(self) -> dict[str, NDArray]:
        last = np.zeros(0) if self.last is None else self.last
        return {
            'score_Y0': self.Y0,
            'score_Y1': self.Y1,
            'score_blocks': np.array(self.blocks),
            'score_last': last,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> ScoreSums:
        values = []
        for k in ('score_Y0', 'score_Y1'):
            v = np.asarray(arrays[k], dtype=np.float64)
            if v.shape != (220, 220) or not np.all(np.isfinite(v)):
                raise ValueError(f'Expected {k} finite of shape (220, 220), got {v.shape}.')
            values.append(v)
        last = np.asarray(arrays.get('score_last', np.zeros(0)), dtype=np.float64)
        if last.shape not in ((0,), (220,)) or not np.all(np.isfinite(last)):
            raise ValueError(f'Expected score_last of shape (220,) or (0,), got {last.shape}.')
        return cls(values[0], values[1], int(arrays['score_blocks']), last if last.size else None)


@dataclass(frozen=True)
class Uncertainty:
    """Standard deviations and excitation of an estimate.

    ``std_mass`` [kg], ``std_com`` (3,) [m], ``std_inertia`` (3, 3) [kg m^2] (of each entry of
    the inertia about the COM); ``cov`` (10, 10) of vech(H); ``condition``: condition number
    of the unit-diagonal normal matrix; ``unexcited``: the parameter directions the motion
    does not excite, each as a short text of its main components; ``identified``: per group
    (mass, com, inertia) whether it is determined (small relative uncertainty, no unexcited
    direction touching it); ``blocks``: how many blocks the covariance rests on.
    """

    std_mass: float
    std_com: NDArray[np.float64]
    std_inertia: NDArray[np.float64]
    cov: NDArray[np.float64]
    condition: float
    unexcited: tuple[str, ...]
    identified: dict[str, bool]
    blocks: int


def weighted_normal_equations(
    sums: FayetSums, force_weight: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normal equations of the force-weighted J (see :meth:`FayetSums.weighted`) in the
    coordinates ``x = vech(H)``: with ``vech(S H S) = D x``, ``N = D N' D``, ``b = D b'``."""
    d = np.array([1.0, 1.0, 1.0, force_weight])
    D = vech(np.outer(d, d))
    Nw, bw = sums.weighted(force_weight).normal_equations()
    return Nw * np.outer(D, D), bw * D


def _derived(x: NDArray[np.float64]) -> NDArray[np.float64]:
    p = InertialParameters.from_pseudo_inertia(unvech(x))
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


def uncertainty(
    sums: FayetSums,
    scores: ScoreSums,
    H: NDArray[np.float64],
    *,
    force_weight: float = 1.0,
    excitation_rtol: float = 1e-4,
) -> Uncertainty:
    """Standard deviations of (m, c, I_G) at the estimate H, and the excitation report.

    ``sums`` are the plain running sums; the normal equations are those of the problem with
    the force residual weighted by ``force_weight`` (as solved), in the coordinates vech(H);
    """
    x = vech(H)
    N = weighted_normal_equations(sums, force_weight)[0]
    # excitation: unit-diagonal normal matrix
    diag = np.sqrt(np.maximum(np.diag(N), 1e-300))
    Ns = N / np.outer(diag, diag)
    w, V = np.linalg.eigh(Ns)
    condition = float(w[-1] / max(w[0], 1e-300 * w[-1]))
    weak = np.flatnonzero(w < excitation_rtol * w[-1])
    unexcited = []
    touched = {g: False for g in _GROUPS}
    for j in weak:
        v = V[:, j] / diag  # back to parameter units
        v = v / np.abs(v).max()
        main = np.flatnonzero(np.abs(v) > 0.3)
        unexcited.append(' '.join(f'{v[i]:+.2f} {PARAMETER_NAMES[i]}' for i in main))
        for g, idx in _GROUPS.items():
            touched[g] |= bool(np.any(np.abs(v[list(idx)]) > 0.3))
    # sandwich covariance
    Ninv = np.linalg.pinv(N, rcond=1e-12)
    # small-sample correction of the middle matrix (as HC1): k blocks, 10 parameters
    k = scores.blocks
    enough = k > 11
    if enough:
        cov = k / (k - 10) * (Ninv @ scores.middle(x, force_weight) @ Ninv)
    else:
        cov = np.full((10, 10), np.inf)
    # derived parameters by a numerical Jacobian (the map is smooth where m > 0)
    h = 1e-7 * np.maximum(np.abs(x), np.abs(x).max() * 1e-6)
    Jac = np.stack(
        [
            (_derived(x + h[i] * e) - _derived(x - h[i] * e)) / (2 * h[i])
            for i, e in enumerate(np.eye(10))
        ],
        axis=1,
    )
    if enough:
        var = np.maximum(np.diag(Jac @ cov @ Jac.T), 0.0)
    else:
        var = np.full(10, np.inf)
    std = np.sqrt(var)
    std_I = np.zeros((3, 3))
    std_I[np.triu_indices(3)] = std[4:]
    std_I = std_I + np.triu(std_I, 1).T
    p = InertialParameters.from_pseudo_inertia(H)
    # radius of gyration: the body's size, the scale of a COM uncertainty
    r_g = float(np.sqrt(max(np.trace(p.inertia), 1e-300) / (2 * p.mass)))
    identified = {
        'mass': not touched['mass'] and std[0] < 0.05 * abs(p.mass),
        'com': not touched['com'] and float(np.linalg.norm(std[1:4])) < 0.1 * r_g,
        'inertia': not touched['inertia']
        and float(np.linalg.norm(std_I)) < 0.1 * float(np.linalg.norm(p.inertia)),
    }
    if not enough:  # too few blocks for a covariance: nothing is known yet
        identified = {g: False for g in identified}
    return Uncertainty(
        float(std[0]),
        std[1:4],
        std_I,
        cov,
        condition,
        tuple(unexcited),
        identified,
        scores.blocks,
    )
