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
  show in the scores. ``M`` is quadratic in x; the running sums keep its coefficients
  (``Σ N_k ⊗ N_k``, ``Σ N_k ⊗ b_k``, ``Σ b_k b_k^T`` and their lag-1 cousins), so memory is
  O(1) in recording length and x may be the final estimate.
- excitation: the normal matrix scaled to unit diagonal, ``Ns = D N D``; its condition number,
  and its eigenvectors of relative eigenvalue below ``1e-6`` are the parameter directions the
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

    Blocks are closed by :meth:`close_block` with that block's normal equations.
    """

    NN: NDArray[np.float64] = field(default_factory=lambda: np.zeros((100, 100)))
    Nb: NDArray[np.float64] = field(default_factory=lambda: np.zeros((100, 10)))
    bb: NDArray[np.float64] = field(default_factory=lambda: np.zeros((10, 10)))
    # lag-1: current block with the previous one
    NN1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((100, 100)))
    Nb1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((100, 10)))
    bN1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((10, 100)))
    bb1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((10, 10)))
    blocks: int = 0
    last_N: NDArray[np.float64] | None = None
    last_b: NDArray[np.float64] | None = None

    def close_block(self, N: NDArray[np.float64], b: NDArray[np.float64]) -> None:
        n, bv = N.reshape(100), b.reshape(10)
        self.NN += np.outer(n, n)
        self.Nb += np.outer(n, bv)
        self.bb += np.outer(bv, bv)
        if self.last_N is not None:
            n0, b0 = self.last_N.reshape(100), self.last_b.reshape(10)
            self.NN1 += np.outer(n, n0)
            self.Nb1 += np.outer(n, b0)
            self.bN1 += np.outer(bv, n0)
            self.bb1 += np.outer(bv, b0)
        self.last_N, self.last_b = N.copy(), b.copy()
        self.blocks += 1

    def break_chain(self) -> None:
        """The next block does not follow the last one (a gap, a restart): no lag-1 term."""
        self.last_N = self.last_b = None

    def scaled(self, factor: float) -> ScoreSums:
        """Forgetting: scores scale with the data weight, their products with its square."""
        f2 = float(factor) ** 2
        out = ScoreSums(
            self.NN * f2,
            self.Nb * f2,
            self.bb * f2,
            self.NN1 * f2,
            self.Nb1 * f2,
            self.bN1 * f2,
            self.bb1 * f2,
            self.blocks,
        )
        if self.last_N is not None:
            out.last_N, out.last_b = self.last_N * factor, self.last_b * factor
        return out

    def middle(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """``M(x) = Σ g g^T + 1/2 Σ (g_k g_{k-1}^T + g_{k-1} g_k^T)``, ``g_k = N_k x - b_k``."""

        def form(NN, Nb, bN, bb):
            # Σ (N_k x - b_k)(N'_k x - b'_k)^T with NN = Σ vec(N_k) vec(N'_k)^T etc.
            A = np.einsum('ijkl,j,l->ik', NN.reshape(10, 10, 10, 10), x, x)
            B = np.einsum('ijk,j->ik', Nb.reshape(10, 10, 10), x)  # Σ (N_k x) b'_k^T
            C = np.einsum('ikl,l->ik', bN.reshape(10, 10, 10), x)  # Σ b_k (N'_k x)^T
            return A - B - C + bb

        M0 = form(self.NN, self.Nb, self.Nb.T.reshape(10, 100), self.bb)
        M1 = form(self.NN1, self.Nb1, self.bN1, self.bb1)
        M = M0 + 0.5 * (M1 + M1.T)
        return 0.5 * (M + M.T)

    _KEYS = ('NN', 'Nb', 'bb', 'NN1', 'Nb1', 'bN1', 'bb1')

    def to_arrays(self) -> dict[str, NDArray]:
        out = {f'score_{k}': getattr(self, k) for k in self._KEYS}
        out['score_blocks'] = np.array(self.blocks)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> ScoreSums:
        template = cls()
        values = {}
        for k in cls._KEYS:
            v = np.asarray(arrays[f'score_{k}'], dtype=np.float64)
            if v.shape != getattr(template, k).shape or not np.all(np.isfinite(v)):
                raise ValueError(
                    f'Expected score_{k} finite of shape '
                    f'{getattr(template, k).shape}, got {v.shape}.'
                )
            values[k] = v
        return cls(**values, blocks=int(arrays['score_blocks']))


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
    excitation_rtol: float = 1e-6,
) -> Uncertainty:
    """Standard deviations of (m, c, I_G) at the estimate H, and the excitation report.

    ``sums`` are the plain running sums; the normal equations are those of the problem with
    the force residual weighted by ``force_weight`` (as solved), in the coordinates vech(H);
    ``scores`` must have been closed with :func:`weighted_normal_equations` of each block.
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
        unexcited.append(' + '.join(f'{v[i]:+.2f} {PARAMETER_NAMES[i]}' for i in main))
        for g, idx in _GROUPS.items():
            touched[g] |= bool(np.any(np.abs(v[list(idx)]) > 0.3))
    # sandwich covariance
    Ninv = np.linalg.pinv(N, rcond=1e-12)
    cov = Ninv @ scores.middle(x) @ Ninv
    # derived parameters by a numerical Jacobian (the map is smooth where m > 0)
    h = 1e-7 * np.maximum(np.abs(x), np.abs(x).max() * 1e-6)
    Jac = np.stack(
        [
            (_derived(x + h[i] * e) - _derived(x - h[i] * e)) / (2 * h[i])
            for i, e in enumerate(np.eye(10))
        ],
        axis=1,
    )
    var = np.maximum(np.diag(Jac @ cov @ Jac.T), 0.0)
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
    if scores.blocks < 5:  # too few blocks for a covariance: say nothing is known yet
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
