"""Uncertainty and excitation of the identification (docs/method.md §3.9).

Symbols (``x`` the n coordinates of the unknowns, :mod:`fayet_ros.core.layout`; the normal
equations of :meth:`fayet_ros.core.sums.FayetSums.normal_equations`):

- ``N_k, b_k``  normal matrix and vector of the data of block k (blocks of ``block`` seconds)
- ``g_k(x) = N_k x - b_k``  the block's score (gradient of its J): with x the true
  parameters, the g_k are zero-mean and, for blocks longer than the filter, nearly
  uncorrelated
- covariance (sandwich, with a lag-1 Newey–West term for the correlation of neighbouring
  blocks) (M28)-(M29)::

      cov(x) = N^-1 M N^-1,   M = Σ_k g_k g_k^T + 1/2 Σ_k (g_k g_{k-1}^T + g_{k-1} g_k^T)

  It needs no noise model: filtering, unequal force and torque noise and pose noise all
  show in the scores. With k blocks, M is scaled by the layout's small-sample factor
  ``k / (k - n)`` (as HC1 does for residuals); below ``n + 2`` blocks there is no
  covariance (infinite standard deviations). ``M`` is quadratic in x (and in the force
  weight): the running sums keep its coefficients (see :class:`ScoreSums`), so memory is
  O(1) in recording length and x may be the final estimate.
- excitation: the normal matrix scaled to unit diagonal, ``Ns = D N D``; its condition number,
  and its eigenvectors of relative eigenvalue below ``1e-4`` are the parameter directions the
  motion does not excite.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.layout import INERTIAL, Layout, unvech
from fayet_ros.core.sums import FayetSums, _scaling, _skew, _sym, normal_equations_of, rhs_of
from fayet_ros.core.transforms import WrenchTransform

__all__ = [
    'ScoreSums',
    'Uncertainty',
    'bias_std_in',
    'derived_jacobian',
    'uncertainty',
    'weighted_normal_equations',
]

# Directions whose eigenvalue in the unit-diagonal normal matrix is below this, relative to
# the largest, are reported as not excited
EXCITATION_RTOL = 1e-4
# A component larger than this (of a direction scaled to max 1) names the parameter
_MAIN_COMPONENT = 0.3
# Identified: relative standard deviation of the mass, of the inertia (Frobenius); the COM's
# standard deviation relative to the body's radius of gyration
IDENTIFIED_MASS = 0.05
IDENTIFIED_COM = 0.1
IDENTIFIED_INERTIA = 0.1


# Closed blocks are turned into score vectors this many at a time (one vectorised solve of
# their normal equations; the products Y0, Y1 are then two matrix products)
_BATCH = 64


# A block's sums as the inputs of its score: (P, Q, C, T) for N (Q symmetric: its upper
# triangle), (X, G) or (Xd, Gd) for b
_QU = np.triu_indices(16)
_N_INPUTS = 16 + _QU[0].size + 16 + 1
_B_INPUTS = 16 + 16
_SCORE_MAPS: dict[Layout, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]] = {}


def _score_maps(
    layout: Layout,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """The linear maps from a block's sums to its score vector's parts: ``A_N`` from
    ``[vec P, triu Q, vec C, T]`` to the upper triangles of ``N_T`` and ``N_F``, the columns
    that make ``[vec N_T, vec N_F]`` of them, and ``A_b`` (32, 2 n) from ``[vec X, vec G]`` to
    ``[b_T, b_F]`` (and from Xd, Gd to bd); from the maps of N (:func:`_normal_map`) and b
    (:func:`rhs_of` of unit sums) at force weights 1 and 2 (``N_T + N_F``, ``N_T + 4 N_F``;
    the basis and the weights are powers of two: the maps are exact)."""
    maps = _SCORE_MAPS.get(layout)
    if maps is not None:
        return maps
    n = layout.n
    N1, N2 = (_normal_map(layout, s) for s in (1.0, 2.0))
    N_F = (N2 - N1) / 3.0
    iu = np.triu_indices(n)
    A = np.concatenate([(N1 - N_F)[:, iu[0], iu[1]], N_F[:, iu[0], iu[1]]], axis=1)
    # Q_ij and Q_ji are one input (Q = ∫ vec Psi vec Psi^T dt)
    A_Q = A[16:272].reshape(16, 16, -1)
    A_Q = A_Q + np.swapaxes(A_Q, 0, 1) - np.where(np.eye(16, dtype=bool)[..., None], A_Q, 0.0)
    A_N = np.concatenate([A[:16], A_Q[_QU], A[272:]])
    tri = np.zeros((n, n), dtype=np.intp)
    tri[iu], tri[iu[1], iu[0]] = np.arange(iu[0].size), np.arange(iu[0].size)
    columns = np.concatenate([tri.reshape(n * n), iu[0].size + tri.reshape(n * n)])
    unit = np.eye(_B_INPUTS).reshape(_B_INPUTS, 2, 4, 4)
    b1, b2 = (rhs_of(unit[:, 0], unit[:, 1], layout, s) for s in (1.0, 2.0))
    b_F = (b2 - b1) / 3.0
    maps = (A_N, np.concatenate([b1 - b_F, b_F], axis=1), columns)
    _SCORE_MAPS[layout] = maps
    return maps


def _normal_map(layout: Layout, force_weight: float) -> NDArray[np.float64]:
    """(289, n, n): the derivatives of :func:`normal_equations_of`'s N by the sums'
    ``[vec P, vec Q, vec C, T]`` (N is linear in them): ``N_ab = <E_a, L(E_b)>`` of
    :meth:`FayetSums.L` term by term, symmetrised, of the weighted sums (the inputs scaled
    as :meth:`FayetSums.weighted` scales them, N as ``D N D``)."""
    E = layout.basis
    H, K = _sym(E), _skew(E)
    # d<E_a, 1/2 (P H_b + H_b P^T)>/dP = 1/2 (E_a H_b^T + E_a^T H_b)
    dP = 0.5 * (np.einsum('axl,byl->xyab', E, H) + np.einsum('aix,biy->xyab', E, H))
    # d<E_a, -1/2 (S_b + S_b^T)>/dQ_ijkl = -sym(E_a)_il H_b,jk
    dQ = -np.einsum('ail,bjk->ijklab', H, H)
    # the C terms: 1/2 (C^T K_b - K_b C) + 1/2 (C H_b - H_b C^T)
    dC = 0.5 * (
        np.einsum('bxl,ayl->xyab', K, E)
        - np.einsum('bix,aiy->xyab', K, E)
        + np.einsum('axl,byl->xyab', E, H)
        - np.einsum('aix,biy->xyab', E, H)
    )
    dT = 0.5 * np.einsum('aij,bij->ab', E, K)
    n = layout.n
    A = np.concatenate(
        [dP.reshape(16, n, n), dQ.reshape(256, n, n), dC.reshape(16, n, n), dT[None]]
    )
    A = 0.5 * (A + np.swapaxes(A, 1, 2))
    s = float(force_weight)
    if s == 1.0:
        return A
    d = np.array([1.0, 1.0, 1.0, s])
    f = (d[:, None] / d[None, :]).reshape(16)
    g = np.concatenate([1.0 / np.outer(d, d).reshape(16), np.outer(f, f).reshape(256), f, [1.0]])
    D = _scaling(layout, s)
    return A * g[:, None, None] * np.outer(D, D)


@dataclass
class ScoreSums:
    """Running coefficients of the sandwich's middle matrix M (see the module docstring).

    Each block is kept as ``y_k = [vec N_T, vec N_F, b_T, b_F]`` (``layout.score_size``
    numbers): its normal equations split into the torque and force parts of J, so that the
    score of any force weight s, ``g_k = (N_T + s^2 N_F) x - (b_T + s^2 b_F)``, is linear in
    y_k. The sums ``Y0 = Σ y_k y_k^T`` and ``Y1 = Σ y_k y_{k-1}^T`` then give M for any x
    and s. Closed blocks wait (as their sums) until ``_BATCH`` of them are turned into
    scores at once; every reader of Y0/Y1 goes through :meth:`flush` first.
    """

    layout: Layout = INERTIAL
    Y0: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    Y1: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    blocks: int = 0
    last: NDArray[np.float64] | None = None
    _pending: list[FayetSums] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        size = self.layout.score_size
        if self.Y0.shape != (size, size):
            self.Y0 = np.zeros((size, size))
        if self.Y1.shape != (size, size):
            self.Y1 = np.zeros((size, size))

    def close_block(self, block: FayetSums) -> None:
        """Add a block of data (its own running sums)."""
        self._pending.append(block)
        self.blocks += 1
        if len(self._pending) >= _BATCH:
            self.flush()

    def flush(self) -> None:
        """Turn the waiting blocks into scores and add their products."""
        if not self._pending:
            return
        blocks, self._pending = self._pending, []
        k = len(blocks)
        # each score vector is linear in the block's sums: two products with fixed maps
        A_N, A_b, columns = _score_maps(self.layout)
        V_N = np.empty((k, _N_INPUTS))
        V_b = np.empty((2 * k, _B_INPUTS))
        for i, b in enumerate(blocks):
            V_N[i, :16] = b.P.reshape(16)
            V_N[i, 16:152] = b.Q[_QU]
            V_N[i, 152:168] = b.C.reshape(16)
            V_N[i, 168] = b.duration
            V_b[i, :16] = b.X.reshape(16)
            V_b[i, 16:] = b.G.reshape(16)
            V_b[k + i, :16] = b.Xd.reshape(16)
            V_b[k + i, 16:] = b.Gd.reshape(16)
        W = V_b @ A_b
        Y = np.concatenate([(V_N @ A_N)[:, columns], W[:k], W[k:]], axis=1)
        # Y0 += Σ y_k y_k^T, Y1 += Σ y_k y_{k-1}^T (the first one with the last before)
        self.Y0 += Y.T @ Y
        self.Y1 += Y[1:].T @ Y[:-1]
        if self.last is not None:
            self.Y1 += np.outer(Y[0], self.last)
        self.last = Y[-1].copy()

    def negate_wrench(self) -> None:
        """The wrench's sign flipped on every block: the b parts of the score vectors change
        sign, ``Y -> D Y D`` with ``D = diag(1 ... 1, -1 ... -1)``."""
        self.flush()
        n2 = 2 * self.layout.n * self.layout.n
        d = np.ones(self.layout.score_size)
        d[n2:] = -1.0  # b and bd (the wrench's derivative changes sign too)
        self.Y0 = self.Y0 * np.outer(d, d)
        self.Y1 = self.Y1 * np.outer(d, d)
        if self.last is not None:
            self.last = self.last * d

    def merge(self, other: ScoreSums) -> ScoreSums:
        """Scores of the blocks of both, two separate recordings (e.g. two bags of one
        payload): the products and the block counts add, and no lag-1 term joins a block of
        one to a block of the other; the next block closed starts a new chain. Raises
        ``ValueError`` for scores of another layout of the unknowns."""
        if other.layout != self.layout:
            raise ValueError(f'Expected scores of {self.layout.n} unknowns, got {other.layout.n}.')
        self.flush()
        other.flush()
        # M = G Y0 G^T + sym(G Y1 G^T) is linear in Y0, Y1: the merged M is the sum
        return ScoreSums(
            self.layout, self.Y0 + other.Y0, self.Y1 + other.Y1, self.blocks + other.blocks
        )

    def folded(self) -> ScoreSums:
        """The same scores with the lag-1 products folded in: ``Y0 + (Y1 + Y1^T) / 2``
        (symmetric), Y1 zero. M (:meth:`middle`) depends on Y1 only through
        ``G (Y1 + Y1^T) G^T / 2``, so it is the same for every x and force weight (to
        rounding), from half the numbers; blocks closed later still add to Y1."""
        self.flush()
        W = self.Y0 + 0.5 * (self.Y1 + self.Y1.T)
        last = None if self.last is None else self.last.copy()
        return ScoreSums(self.layout, 0.5 * (W + W.T), np.zeros_like(self.Y1), self.blocks, last)

    def break_chain(self) -> None:
        """The next block does not follow the last one (a gap, a restart): no lag-1 term."""
        self.flush()
        self.last = None

    def scaled(self, factor: float) -> ScoreSums:
        """Forgetting: scores scale with the data weight, their products with its square."""
        f = float(factor)
        self.flush()
        last = None if self.last is None else self.last * f
        return ScoreSums(self.layout, self.Y0 * f * f, self.Y1 * f * f, self.blocks, last)

    def middle(
        self, x: NDArray[np.float64], force_weight: float, lag: float = 0.0
    ) -> NDArray[np.float64]:
        """``M = Σ g_k g_k^T + 1/2 Σ (g_k g_{k-1}^T + g_{k-1} g_k^T)`` at x, the weight and the
        clock offset: ``g_k = (N_T + s^2 N_F) x - (b_T + s^2 b_F) - lag (bd_T + s^2 bd_F)``."""
        self.flush()
        n = self.layout.n
        s2 = float(force_weight) ** 2
        Kx = np.kron(np.eye(n), x[None, :])  # (n, n^2): vec(N) -> N x
        eye = np.eye(n)
        G = np.concatenate(
            [Kx, s2 * Kx, -eye, -s2 * eye, -lag * eye, -lag * s2 * eye], axis=1
        )  # g = G y
        M1 = G @ self.Y1 @ G.T
        M = G @ self.Y0 @ G.T + 0.5 * (M1 + M1.T)
        return 0.5 * (M + M.T)

    def to_arrays(self) -> dict[str, NDArray]:
        self.flush()
        last = np.zeros(0) if self.last is None else self.last
        return {
            'score_Y0': self.Y0,
            'score_Y1': self.Y1,
            'score_blocks': np.array(self.blocks),
            'score_last': last,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray], layout: Layout) -> ScoreSums:
        size = layout.score_size
        values = []
        for k in ('score_Y0', 'score_Y1'):
            v = np.asarray(arrays[k], dtype=np.float64)
            if v.shape != (size, size) or not np.all(np.isfinite(v)):
                raise ValueError(f'Expected {k} finite of shape ({size}, {size}), got {v.shape}.')
            values.append(v)
        last = np.asarray(arrays.get('score_last', np.zeros(0)), dtype=np.float64)
        if last.shape not in ((0,), (size,)) or not np.all(np.isfinite(last)):
            raise ValueError(f'Expected score_last of shape ({size},) or (0,), got {last.shape}.')
        return cls(
            layout, values[0], values[1], int(arrays['score_blocks']), last if last.size else None
        )


@dataclass(frozen=True)
class Uncertainty:
    """Standard deviations and excitation of an estimate.

    ``std_mass`` [kg], ``std_com`` (3,) [m], ``std_inertia`` (3, 3) [kg m^2] (of each entry of
    the inertia about the COM), ``std_bias_force`` [N] and ``std_bias_torque`` [N m] (3,)
    each, None when the bias is not estimated; ``cov`` (n, n) of the layout's coordinates;
    ``condition``: condition number of the unit-diagonal normal matrix; ``unexcited``: the
    parameter directions the motion does not excite, each as a short text of its main
    components; ``identified``: per group (mass, com, inertia) whether it is determined
    (small relative uncertainty, no unexcited direction touching it); ``blocks``: how many
    blocks the covariance rests on; ``regularised``: the standard deviations are the
    posterior ones of an estimate with a prior body (M44).
    """

    std_mass: float
    std_com: NDArray[np.float64]
    std_inertia: NDArray[np.float64]
    cov: NDArray[np.float64]
    condition: float
    unexcited: tuple[str, ...]
    identified: dict[str, bool]
    blocks: int
    std_bias_force: NDArray[np.float64] | None = None
    std_bias_torque: NDArray[np.float64] | None = None
    regularised: bool = False

    @property
    def known(self) -> bool:
        """Whether there were enough blocks for a covariance (else every std is infinite)."""
        return bool(np.isfinite(self.std_mass))


def bias_std_in(
    u: Uncertainty, transform: WrenchTransform | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The bias's standard deviations (force, torque) in the recorded wrench's frame: the
    covariance of (b_F, b_M) in B carried by the linear map of :meth:`WrenchTransform.back`
    (the torque's takes the force's share through the lever arm)."""
    if u.std_bias_force is None or u.std_bias_torque is None:
        return None
    if transform is None or transform.identity:
        return u.std_bias_force, u.std_bias_torque
    cov = u.cov[10:16, 10:16]  # (b_F, b_M) coordinates of the layout
    # back() of each unit vector of (b_F, b_M): the columns of the map
    columns = [np.concatenate(transform.back(e[:3], e[3:])) for e in np.eye(6)]
    A = np.stack(columns, axis=1)
    std = np.sqrt(np.maximum(np.diag(A @ cov @ A.T), 0.0))
    return std[:3], std[3:]


def weighted_normal_equations(
    sums: FayetSums, force_weight: float, layout: Layout = INERTIAL
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normal equations of the force-weighted J (see :meth:`FayetSums.weighted`) in the
    layout's coordinates x of the unweighted unknowns (:func:`normal_equations_of`)."""
    N, b = normal_equations_of(
        sums.P[None], sums.Q[None], sums.X[None], sums.C[None], sums.G[None],
        np.array([sums.duration]), layout, force_weight,
    )  # fmt: skip
    return N[0], b[0]


def _derived(x: NDArray[np.float64]) -> NDArray[np.float64]:
    # (m, c, upper triangle of I_G) of the H part of x
    p = InertialParameters.from_pseudo_inertia(unvech(x[:10]))
    return np.concatenate([[p.mass], p.com, p.inertia[np.triu_indices(3)]])


def _derived_many(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_derived` of each row of x (k, >= 10), in the same operations element by
    element (:meth:`InertialParameters.from_pseudo_inertia`), so the same numbers."""
    H = unvech(x[:, :10])
    m = H[:, 3, 3]
    c = H[:, :3, 3] / m[:, None]
    K0 = 0.5 * (H[:, :3, :3] + np.swapaxes(H[:, :3, :3], 1, 2))
    trace = (K0[:, 0, 0] + K0[:, 1, 1]) + K0[:, 2, 2]
    I_A = trace[:, None, None] * np.eye(3) - K0
    cc = np.array([float(ci @ ci) for ci in c])  # the dot product of _steiner, row by row
    steiner = m[:, None, None] * (cc[:, None, None] * np.eye(3) - c[:, :, None] * c[:, None, :])
    I_G = I_A - steiner
    I_G = 0.5 * (I_G + np.swapaxes(I_G, 1, 2))
    iu = np.triu_indices(3)
    return np.concatenate([m[:, None], c, I_G[:, iu[0], iu[1]]], axis=1)


def derived_jacobian(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``d(m, c, upper triangle of I_G) / dx`` (10, n) at coordinates x (n,) of a layout, by
    central differences (the map is smooth where m > 0); zero columns for the bias."""
    xh = x[:10]
    h = 1e-7 * np.maximum(np.abs(xh), np.abs(xh).max() * 1e-6)
    steps = np.zeros((10, x.shape[0]))
    steps[np.arange(10), np.arange(10)] = h
    forward, backward = _derived_many(x + steps), _derived_many(x - steps)
    Jac = np.zeros((10, x.shape[0]))
    Jac[:, :10] = ((forward - backward) / (2 * h[:, None])).T
    return Jac


def _posterior(cov: NDArray[np.float64], P: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(cov^-1 + P)^-1`` for a positive semi-definite P, by Woodbury with ``P = U U^T``:
    ``cov - cov U (E + U^T cov U)^-1 U^T cov`` (no inverse of cov, which may be huge along
    the directions the data leave open)."""
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    keep = w > 1e-14 * max(float(w.max()), 1e-300)
    U = V[:, keep] * np.sqrt(w[keep])
    CU = cov @ U
    inner_ = np.eye(U.shape[1]) + U.T @ CU
    out = cov - CU @ np.linalg.solve(inner_, CU.T)
    return 0.5 * (out + out.T)


def uncertainty(
    sums: FayetSums,
    scores: ScoreSums,
    Z: NDArray[np.float64],
    *,
    force_weight: float = 1.0,
    lag: float = 0.0,
    prior_precision: NDArray[np.float64] | None = None,
    scores_at: NDArray[np.float64] | None = None,
) -> Uncertainty:
    """Standard deviations of (m, c, I_G) (and the bias) at the estimate Z, and the
    excitation report.

    ``sums`` are the plain running sums; the normal equations are those of the problem with
    the force residual weighted by ``force_weight`` (as solved), in the layout's coordinates.
    ``scores_at``: where the block scores are evaluated (default Z; with a prior the
    data-only estimate, where they have zero mean). ``prior_precision`` (n, n): a prior's
    precision in the same coordinates; the covariance is then the posterior one
    ``(cov^-1 + P)^-1`` (M44), and ``identified`` judges it alone (the prior informs the
    directions the data leave open; ``unexcited`` still lists them).
    """
    layout = scores.layout
    x = layout.pack(Z)
    N = weighted_normal_equations(sums, force_weight, layout)[0]
    condition, unexcited, touched = _excitation(N, layout)
    k = scores.blocks
    enough = k >= layout.min_blocks
    if enough:
        x_scores = x if scores_at is None else layout.pack(scores_at)
        cov = _sandwich(N, scores, x_scores, force_weight, lag)
        if prior_precision is not None:
            cov = _posterior(cov, prior_precision)
    else:
        cov = np.full((layout.n, layout.n), np.inf)
    Jac = derived_jacobian(x)
    var = np.maximum(np.diag(Jac @ cov @ Jac.T), 0.0) if enough else np.full(10, np.inf)
    std = np.sqrt(var)
    std_I = np.zeros((3, 3))
    std_I[np.triu_indices(3)] = std[4:]
    std_I = std_I + np.triu(std_I, 1).T
    std_bias = {}
    for g in ('bias_force', 'bias_torque'):
        if g in layout.groups:
            std_bias[g] = np.sqrt(np.maximum(np.diag(cov)[list(layout.groups[g])], 0.0))
    if prior_precision is not None:
        touched = {g: False for g in touched}
    identified = _identified(Z, std, std_I, touched)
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
        k,
        std_bias.get('bias_force'),
        std_bias.get('bias_torque'),
        prior_precision is not None,
    )


def _excitation(
    N: NDArray[np.float64], layout: Layout
) -> tuple[float, list[str], dict[str, bool]]:
    """The condition number of the unit-diagonal normal matrix, its weak directions (each a
    line of its main components) and the groups of unknowns they touch."""
    names = layout.names
    diag = np.sqrt(np.maximum(np.diag(N), 1e-300))
    Ns = N / np.outer(diag, diag)
    w, V = np.linalg.eigh(Ns)
    condition = float(w[-1] / max(w[0], 1e-300 * w[-1]))
    weak = np.flatnonzero(w < EXCITATION_RTOL * w[-1])
    unexcited = []
    touched = {g: False for g in layout.groups}
    for j in weak:
        v = V[:, j] / diag  # back to parameter units
        v = v / np.abs(v).max()
        main = np.flatnonzero(np.abs(v) > _MAIN_COMPONENT)
        unexcited.append(' '.join(f'{v[i]:+.2f} {names[i]}' for i in main))
        for g, idx in layout.groups.items():
            touched[g] |= bool(np.any(np.abs(v[list(idx)]) > _MAIN_COMPONENT))
    return condition, unexcited, touched


def _sandwich(
    N: NDArray[np.float64], scores: ScoreSums, x: NDArray[np.float64], s: float, lag: float
) -> NDArray[np.float64]:
    """The sandwich covariance ``N^-1 M N^-1`` of the block scores at x, with the layout's
    small-sample factor."""
    Ninv = np.linalg.pinv(N, rcond=1e-12)
    M = scores.middle(x, s, lag)
    return scores.layout.small_sample_factor(scores.blocks) * (Ninv @ M @ Ninv)


def _identified(
    Z: NDArray[np.float64],
    std: NDArray[np.float64],
    std_I: NDArray[np.float64],
    touched: dict[str, bool],
) -> dict[str, bool]:
    """Whether mass, COM and inertia are identified: in no weak direction and their standard
    deviations small against the body (the COM's against its radius of gyration)."""
    p = InertialParameters.from_pseudo_inertia(0.5 * (Z + Z.T))
    # radius of gyration: the body's size, the scale of a COM uncertainty
    r_g = float(np.sqrt(max(np.trace(p.inertia), 1e-300) / (2 * p.mass)))
    return {
        'mass': bool(not touched['mass'] and std[0] < IDENTIFIED_MASS * abs(p.mass)),
        'com': not touched['com'] and float(np.linalg.norm(std[1:4])) < IDENTIFIED_COM * r_g,
        'inertia': not touched['inertia']
        and float(np.linalg.norm(std_I)) < IDENTIFIED_INERTIA * float(np.linalg.norm(p.inertia)),
    }
