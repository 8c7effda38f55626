"""Prior knowledge of the body's geometry: where its mass must lie, and a prior body
(docs/method.md §3.14).

Symbols (body frame B, SI units; ``<A, B> = tr(A B^T)``):

- ``H`` (4, 4): the Fayet matrix ``∫ [r; 1][r; 1]^T dm`` (:mod:`fayet_ros.core.inertia`)
- ``Q_k`` (4, 4) symmetric: a bounding condition ``tr(Q_k H) = ∫ q_k(r) dm >= 0`` with
  ``q_k(r) = [r; 1]^T Q_k [r; 1]`` a quadratic that is >= 0 wherever mass may be (M37):

  - slab k of a box ``lo <= r <= hi``: ``q_k = (x_k - lo_k)(hi_k - x_k)``, three of them;
  - an ellipsoid ``(r - c)^T A (r - c) <= 1``: ``q = 1 - (r - c)^T A (r - c)``

  Both are linear in H (Wensing, Kim & Slotine 2017 [R1]). They are necessary conditions
  for the mass to lie in the region; for an ellipsoid, with H ≻ 0, also sufficient [R1].
- ``H0`` (4, 4): a prior body's Fayet matrix; ``D(H || H0) = -log det(H H0^-1) +
  tr(H0^-1 H) - 4`` the log-det Bregman divergence (Lee, Wensing & Park 2020 [R12]) (M38),
  invariant under ``H -> S H S^T`` (so the same in the weighted unknowns of (M23))
- ``lam`` (λ, dimensionless): the prior's weight relative to the data's noise. The estimate
  minimises ``J / sigma2 + lam D``, ``sigma2`` the data's noise scale; as a density
  ``exp(-lam D)`` is a Wishart distribution of H with mode H0 and ``2 lam + 5`` degrees of
  freedom, whose normaliser is :func:`log_wishart_normaliser` (M40)

Geometry of files: :func:`mesh_pseudo_inertia` (uniform density, exact, from the signed
tetrahedra of a closed triangle mesh), :func:`min_volume_ellipsoid` (Khachiyan's
algorithm). The files themselves are read by :mod:`fayet_ros.pipeline.prior_files`.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters, check_consistency

__all__ = [
    'SIGMA_PRIOR_WEIGHT',
    'PriorError',
    'Bounds',
    'PriorBody',
    'Prior',
    'box_conditions',
    'ellipsoid_condition',
    'min_volume_ellipsoid',
    'mesh_pseudo_inertia',
    'open_edges',
    'bregman',
    'bregman_hessian',
    'log_wishart_normaliser',
]


#: The largest prior weight the standard deviations credit (M44): ``1 / 0.1**2``, a prior
#: body trusted to about 10 % (near H0, ``lam D`` is ``lam / 2`` times the squared Frobenius
#: norm of ``H0^-1/2 (H - H0) H0^-1/2``: a relative spread of ``1 / sqrt(lam)``). Where the
#: data are silent the evidence cannot see a prior's error and gives weights up to 1e8;
#: a uniform-density mesh is a model of the body, not a measurement of it. The estimate
#: keeps the evidence's weight; only its σ are so bounded (measured, bench_priors.py:
#: ±2σ coverage 77.1 % uncapped, 97.1 % capped at 100, 92.5 % at 1000; 8 tools x 3 seeds).
SIGMA_PRIOR_WEIGHT = 100.0

#: The minimum-volume ellipsoid adds at most this many of the points outside its working
#: set's ellipsoid per round (the farthest first): more make each Newton step slower, fewer
#: the rounds more.
_ADDED = 64
#: Newton steps per centring of its barrier (from the last centre, 5-20 are taken).
_NEWTON_STEPS = 100
# the upper triangle of a symmetric 4x4 W as 10 numbers: x^T W x = Σ _TWICE x_i x_j W_ij,
# and the symmetric basis matrices of those numbers
_UPPER = np.triu_indices(4)
_TWICE = np.where(_UPPER[0] == _UPPER[1], 1.0, 2.0)
_BASIS = np.zeros((10, 4, 4))
_BASIS[np.arange(10), _UPPER[0], _UPPER[1]] = 1.0
_BASIS[np.arange(10), _UPPER[1], _UPPER[0]] = 1.0
#: Triangles per block in mesh_pseudo_inertia: its memory stays a few MB for any mesh.
_BLOCK = 1 << 16


class PriorError(ValueError):
    """A prior that cannot be used (a box with min > max, a body that is not positive
    definite, a mesh that is not closed ...); the message says what came."""


def _flat(A: ArrayLike) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(A, dtype=np.float64).ravel())


def box_conditions(lo: ArrayLike, hi: ArrayLike) -> NDArray[np.float64]:
    """The three slab matrices ``Q_k`` (3, 4, 4) of the box ``lo <= r <= hi`` (M37):
    ``(x_k - lo_k)(hi_k - x_k) = -x_k^2 + (lo_k + hi_k) x_k - lo_k hi_k``."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    Q = np.zeros((3, 4, 4))
    for k in range(3):
        Q[k, k, k] = -1.0
        Q[k, k, 3] = Q[k, 3, k] = 0.5 * (lo[k] + hi[k])
        Q[k, 3, 3] = -lo[k] * hi[k]
    return Q


def ellipsoid_condition(center: ArrayLike, A: ArrayLike) -> NDArray[np.float64]:
    """``Q`` (4, 4) of the ellipsoid ``(r - c)^T A (r - c) <= 1`` (M37):
    ``[[-A, A c], [c^T A, 1 - c^T A c]]``."""
    c, A = np.asarray(center, dtype=np.float64), np.asarray(A, dtype=np.float64)
    Q = np.zeros((4, 4))
    Q[:3, :3] = -A
    Q[:3, 3] = Q[3, :3] = A @ c
    Q[3, 3] = 1.0 - c @ A @ c
    return Q


def _uniform_box(lo: NDArray, hi: NDArray) -> NDArray[np.float64]:
    # H per unit mass of the uniform box: K = diag(size^2 / 12) + c c^T
    c, size = 0.5 * (lo + hi), hi - lo
    H = np.eye(4)
    H[:3, :3] = np.diag(size**2 / 12.0) + np.outer(c, c)
    H[:3, 3] = H[3, :3] = c
    return H


def _uniform_ellipsoid(c: NDArray, A: NDArray) -> NDArray[np.float64]:
    # H per unit mass of the uniform solid ellipsoid: ∫ (r - c)(r - c)^T dm / m = A^-1 / 5
    H = np.eye(4)
    H[:3, :3] = np.linalg.inv(A) / 5.0 + np.outer(c, c)
    H[:3, 3] = H[3, :3] = c
    return H


def _spanning_start(P: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices of a few extreme points that span the volume (Kumar & Yildirim's start): the
    extremes along the principal axes and the diagonals between them, then, while they lie on
    a plane or a line, the point farthest from their affine hull."""
    _, vectors = np.linalg.eigh(np.cov(P.T))
    signs = np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]]) / np.sqrt(3.0)
    proj = P @ np.concatenate([vectors, vectors @ signs.T], axis=1)
    S = np.unique(np.concatenate([proj.argmax(axis=0), proj.argmin(axis=0)]))
    scale = np.abs(P).max()
    while True:
        Q = P[S] - P[S].mean(axis=0)
        _, s, Vt = np.linalg.svd(Q, full_matrices=False)
        span = Vt[s > 1e-9 * scale]
        if span.shape[0] == P.shape[1]:
            return S
        R = P - P[S].mean(axis=0)
        R = R - (R @ span.T) @ span
        S = np.append(S, int(np.argmax(np.einsum('ij,ij->i', R, R))))


def _sym(w: NDArray[np.float64]) -> NDArray[np.float64]:
    # the symmetric 4x4 matrix of its upper triangle (10 numbers, row by row)
    W = np.empty((4, 4))
    W[_UPPER] = w
    W[_UPPER[1], _UPPER[0]] = w
    return W


def _centre(
    X: NDArray[np.float64], w: NDArray[np.float64], t: float
) -> tuple[NDArray[np.float64], int]:
    """The minimiser of ``t (-log det W) - Σ_i log(1 - x_i^T W x_i)`` over the upper triangle
    ``w`` of W, by damped Newton steps from a strictly feasible ``w``; and the steps taken."""
    A = X[:, _UPPER[0]] * X[:, _UPPER[1]] * _TWICE  # x_i^T W x_i = A_i . w

    def value(v: NDArray[np.float64]) -> float:
        s = 1.0 - A @ v
        if s.min() <= 0:
            return math.inf
        try:
            L = np.linalg.cholesky(_sym(v))
        except np.linalg.LinAlgError:
            return math.inf
        return float(-2.0 * t * np.log(np.diag(L)).sum() - np.log(s).sum())

    f = value(w)
    for steps in range(_NEWTON_STEPS):
        G = np.linalg.inv(_sym(w))
        s = 1.0 - A @ w
        grad = -t * _TWICE * G[_UPPER] + A.T @ (1.0 / s)
        GE = G @ _BASIS
        hess = t * np.einsum('pab,qba->pq', GE, GE) + (A / (s * s)[:, None]).T @ A
        dw = -np.linalg.solve(hess, grad)
        decrement = float(-grad @ dw)  # the Newton decrement squared
        if decrement <= 1e-12:
            return w, steps
        step = 1.0  # backtracking (Armijo), which also keeps W > 0 and every point inside
        while (fn := value(w + step * dw)) > f - 0.25 * step * decrement:
            step *= 0.5
            if step < 1e-12:
                return w, steps
        w, f = w + step * dw, fn
    return w, _NEWTON_STEPS


def _lifted_ellipsoid(
    X: NDArray[np.float64], W: NDArray[np.float64], tol: float
) -> NDArray[np.float64]:
    """W of the minimum-volume ellipsoid ``x^T W x <= 1`` centred at 0 that holds the points
    X (n, 4), by the barrier method from a W that holds them strictly: the centres for
    ``t = 1, 20, 400, ...`` until the duality gap ``n / t`` (in ``log det W``) is below ``tol``."""
    w, t = W[_UPPER].copy(), 1.0
    while True:
        w, _ = _centre(X, w, t)
        if X.shape[0] / t <= tol:
            return _sym(w)
        t *= 20.0


def min_volume_ellipsoid(
    points: ArrayLike, *, tol: float = 1e-9
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(c, A)``: the minimum-volume ellipsoid ``(r - c)^T A (r - c) <= 1`` enclosing the
    points (n, 3), scaled so that every point lies inside.

    Khachiyan's lifting: the points ``x = [r; 1]`` in 4-D, the smallest ellipsoid
    ``x^T W x <= 1`` centred at 0 that holds them (convex in the 10 numbers of W), cut by the
    plane ``x_4 = 1``. Solved by a barrier method with Newton steps, to a duality gap of
    ``tol`` in ``log det W``, on a working set (Sun & Freund 2004): a few extreme points to
    start, then after each solve the farthest of the points outside its ellipsoid (by more
    than ``tol``) are added. Only the few points that can touch the ellipsoid enter the
    solve, and each round costs one pass over all of them.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 4 or not np.all(np.isfinite(P)):
        raise PriorError(f'Expected at least 4 finite points of shape (n, 3), got {P.shape}.')
    spread = P - P.mean(axis=0)
    if np.linalg.matrix_rank(spread, tol=1e-9 * max(np.abs(spread).max(), 1e-300)) < 3:
        raise PriorError('Expected points that span a volume, got points on a plane or a line.')
    # the ellipsoid is affine-equivariant: solved for the points in a unit box about 0
    lo, hi = P.min(axis=0), P.max(axis=0)
    origin, size = 0.5 * (lo + hi), float((hi - lo).max())
    U = (P - origin) / size
    X = np.concatenate([U, np.ones((U.shape[0], 1))], axis=1)  # lifted points (n, 4)
    S = _spanning_start(U)
    M = np.linalg.inv(X[S].T @ X[S] / S.size)  # the start's ellipsoid, shrunk to hold it
    W = M / (1.01 * np.einsum('ij,jk,ik->i', X[S], M, X[S]).max())
    while True:
        W = _lifted_ellipsoid(X[S], W, tol)
        q = np.einsum('ij,jk,ik->i', X, W, X)
        outside = np.flatnonzero(q > 1.0 + tol)
        if outside.size == 0:
            break
        S = np.concatenate([S, outside[np.argsort(q[outside])[::-1][:_ADDED]]])
        W = W / (q.max() * (1.0 + 1e-3))  # holds the new working set strictly
    # the cut x_4 = 1: r^T W11 r + 2 w^T r + w44 <= 1, i.e. (r - c)^T W11 (r - c) <= rho
    c = -np.linalg.solve(W[:3, :3], W[:3, 3])
    A = W[:3, :3] / (1.0 - W[3, 3] - float(W[:3, 3] @ c))
    A = A / float(np.einsum('ij,jk,ik->i', U - c, A, U - c).max())
    A = A / size**2
    return origin + size * c, 0.5 * (A + A.T)


def mesh_pseudo_inertia(
    vertices: ArrayLike, faces: ArrayLike, *, density: float = 1.0
) -> NDArray[np.float64]:
    """H (4, 4) of the solid bounded by a closed, consistently oriented triangle mesh at
    uniform ``density`` [kg/m^3]: the sum over faces of the signed tetrahedra (origin, a, b,
    c), each ``∫ r~ r~^T dV = V/20 (Σ_i v~_i v~_i^T + (Σ_i v~_i)(Σ_i v~_i)^T)`` over its four
    vertices in homogeneous coordinates ``v~ = [v; 1]`` (exact for a polyhedron) (M39). The
    sign is that of the enclosed volume: inward-facing normals are turned outward."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or F.shape[0] < 4:
        raise PriorError(
            f'Expected vertices (n, 3) and at least 4 triangles (m, 3), got {V.shape}, {F.shape}.'
        )
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise PriorError(
            f'Expected triangles of vertex indices 0 .. {V.shape[0] - 1}, got indices '
            f'{F.min()} .. {F.max()}.'
        )
    origin = np.array([0.0, 0.0, 0.0, 1.0])
    H = np.zeros((4, 4))
    for first in range(0, F.shape[0], _BLOCK):  # in blocks: no (m, 4, 4) arrays
        tri = V[F[first : first + _BLOCK]]  # (b, 3, 3): a, b, c of each face
        w = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 120.0  # V / 20
        h = np.concatenate([tri, np.ones((tri.shape[0], 3, 1))], axis=2)  # (b, 3, 4)
        total = h.sum(axis=1) + origin  # Σ of the four homogeneous vertices
        flat = h.reshape(-1, 4)
        H += (flat * np.repeat(w, 3)[:, None]).T @ flat  # Σ V/20 (a a^T + b b^T + c c^T)
        H += (total * w[:, None]).T @ total + w.sum() * np.outer(origin, origin)
    if H[3, 3] < 0:
        H = -H
    return density * H


def open_edges(faces: ArrayLike) -> int:
    """How many directed edges of the triangles have no opposite edge: 0 for a closed,
    consistently oriented surface (what the tetrahedra of :func:`mesh_pseudo_inertia` need),
    also when several closed bodies touch along shared faces (a multi-part CAD export).

    Per vertex pair {a, b}: ``|#(a -> b) - #(b -> a)|``, summed; the pairs by one sort of the
    edges (O(m log m) time, O(m) memory for m triangles)."""
    F = np.asarray(faces, dtype=np.int64)
    if F.size == 0:
        return 0
    if F.ndim != 2 or F.shape[1] != 3 or F.min() < 0:
        raise PriorError(f'Expected triangles (m, 3) of vertex indices >= 0, got {F.shape}.')
    tail, head = F.ravel(), F[:, [1, 2, 0]].ravel()  # edges a->b, b->c, c->a of each triangle
    if int(F.max()) >= 1 << 31:  # (a packed key needs n^2 < 2^63)
        _, F = np.unique(F, return_inverse=True)
        tail, head = F.ravel(), F.reshape(-1, 3)[:, [1, 2, 0]].ravel()
    n = int(max(tail.max(), head.max())) + 1
    key = np.minimum(tail, head) * n + np.maximum(tail, head)  # the pair, either direction
    direction = np.sign(head - tail)  # +1 from the smaller index, -1 back, 0 a degenerate edge
    order = np.argsort(key, kind='stable')
    key, direction = key[order], direction[order]
    del order
    runs = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
    return int(np.abs(np.add.reduceat(direction, runs)).sum())


def bregman(H: NDArray[np.float64], H0: NDArray[np.float64]) -> float:
    """``D(H || H0) = -log det(H H0^-1) + tr(H0^-1 H) - 4`` (M38); inf if H is not ≻ 0."""
    try:
        L = np.linalg.cholesky(0.5 * (H + H.T))
    except np.linalg.LinAlgError:
        return math.inf
    L0 = np.linalg.cholesky(H0)
    W = np.linalg.solve(L0, L)  # W W^T = L0^-1 H L0^-T
    return float(np.sum(W * W) - 2.0 * np.log(np.abs(np.diag(W))).sum() - 4.0)


def bregman_hessian(H: NDArray[np.float64], basis: NDArray[np.float64]) -> NDArray[np.float64]:
    """The Hessian of ``D(. || H0)`` at H in the coordinates of ``basis`` (n, 4, 4), the
    symmetric ones of a :class:`~fayet_ros.core.layout.Layout` (zero rows for the bias's):
    ``<E_a, H^-1 E_b H^-1>``, independent of H0."""
    Hinv = np.linalg.inv(0.5 * (H + H.T))
    E = 0.5 * (basis + np.swapaxes(basis, 1, 2))
    HE = Hinv @ E  # (n, 4, 4)
    return np.einsum('aij,bji->ab', HE, HE)


def log_wishart_normaliser(lam: float) -> float:
    """``log ∫_{H ≻ 0} exp(-lam D(H || H0)) dH - 5/2 log det H0`` (the measure ``Π_{i<=j}
    dH_ij`` of the ten coordinates (M5)) (M40): with ``a = lam + 5/2``,
    ``4 lam + log Γ_4(a) - 4 a log lam``, ``Γ_4(a) = π^3 Γ(a) Γ(a - 1/2) Γ(a - 1) Γ(a - 3/2)``
    (the Wishart integral ``∫ det(H)^(a - 5/2) exp(-tr(B H)) dH = Γ_4(a) det(B)^-a`` with
    ``B = lam H0^-1``)."""
    a = lam + 2.5
    log_gamma4 = 3.0 * math.log(math.pi) + sum(math.lgamma(a - 0.5 * j) for j in range(4))
    return 4.0 * lam + log_gamma4 - 4.0 * a * math.log(lam)


# ---------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class Bounds:
    """Where the mass must lie: the conditions ``tr(Q_k H) >= 0`` (M37).

    ``conditions``: the ``Q_k``, each as 16 numbers (row-major 4x4), ``names`` one per
    condition (``x slab``, ``ellipsoid`` ...); ``interior``: H per unit mass of a body that
    satisfies every condition strictly (the barrier's start); ``source``: what the user
    gave, in words. Tuples, so that settings compare and hash.
    """

    conditions: tuple[tuple[float, ...], ...]
    names: tuple[str, ...]
    interior: tuple[float, ...]
    source: str

    @property
    def Q(self) -> NDArray[np.float64]:
        """The condition matrices (k, 4, 4)."""
        return np.array(self.conditions, dtype=np.float64).reshape(-1, 4, 4)

    def margins(self, H: ArrayLike) -> NDArray[np.float64]:
        """``tr(Q_k H)`` for each condition (>= 0 where the mass may lie) [kg m^2]."""
        return np.einsum('kij,ij->k', self.Q, np.asarray(H, dtype=np.float64))

    def satisfied(self, H: ArrayLike, *, rtol: float = 1e-9) -> bool:
        """Whether every condition holds, to ``rtol`` of ``tr(|Q_k| |H|)`` (rounding)."""
        H = np.asarray(H, dtype=np.float64)
        scale = np.einsum('kij,ij->k', np.abs(self.Q), np.abs(H))
        return bool(np.all(self.margins(H) >= -rtol * scale))

    @classmethod
    def box(cls, lo: ArrayLike, hi: ArrayLike, *, source: str = 'box') -> Bounds:
        """The box ``lo <= r <= hi`` (B axes, m); PriorError when ``lo < hi`` fails."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(np.r_[lo, hi])):
            raise PriorError(f'Expected a box as 3 finite minima and 3 maxima, got {lo}, {hi}.')
        if not np.all(lo < hi):
            bad = ', '.join('xyz'[k] for k in np.flatnonzero(~(lo < hi)))
            raise PriorError(
                f'Expected a box with min < max on every axis, got min {lo.tolist()} and '
                f'max {hi.tolist()} (not on {bad}).'
            )
        return cls(
            tuple(_flat(Q) for Q in box_conditions(lo, hi)),
            ('x slab', 'y slab', 'z slab'),
            _flat(_uniform_box(lo, hi)),
            source,
        )

    @classmethod
    def ellipsoid(cls, center: ArrayLike, A: ArrayLike, *, source: str = 'ellipsoid') -> Bounds:
        """The ellipsoid ``(r - c)^T A (r - c) <= 1``, A symmetric positive definite."""
        c, M = np.asarray(center, dtype=np.float64), np.asarray(A, dtype=np.float64)
        if c.shape != (3,) or M.shape != (3, 3) or not np.all(np.isfinite(M)):
            raise PriorError(
                f'Expected a centre (3,) and a matrix (3, 3), got {c.shape}, {M.shape}.'
            )
        M = 0.5 * (M + M.T)
        if not np.linalg.eigvalsh(M)[0] > 0:
            raise PriorError('Expected an ellipsoid of positive semi-axes, got a degenerate one.')
        return cls(
            (_flat(ellipsoid_condition(c, M)),),
            ('ellipsoid',),
            _flat(_uniform_ellipsoid(c, M)),
            source,
        )

    @classmethod
    def points(cls, points: ArrayLike, *, source: str = 'points') -> Bounds:
        """The minimum-volume ellipsoid enclosing the points (a mesh's vertices, a point
        cloud), with the slabs of their axis-aligned box."""
        P = np.asarray(points, dtype=np.float64)
        c, A = min_volume_ellipsoid(P)
        box = cls.box(P.min(axis=0), P.max(axis=0), source=source)
        ell = cls.ellipsoid(c, A, source=source)
        return box.join(ell, source=source)

    def join(self, other: Bounds, *, source: str | None = None) -> Bounds:
        """Both sets of conditions; the interior is whichever part's interior satisfies all
        of them strictly (PriorError when neither does: the regions barely overlap)."""
        conditions = self.conditions + other.conditions
        joined = Bounds(
            conditions, self.names + other.names, self.interior,
            source or f'{self.source}; {other.source}',
        )  # fmt: skip
        for candidate in (self.interior, other.interior):
            H = np.array(candidate).reshape(4, 4)
            if np.all(joined.margins(H) > 0):
                return Bounds(joined.conditions, joined.names, candidate, joined.source)
        raise PriorError(
            f'Expected bounding regions that overlap, got {self.source} and {other.source} '
            'with no uniform body inside both.'
        )


@dataclass(frozen=True)
class PriorBody:
    """A prior body: its Fayet matrix H0 (16 numbers, row-major), whether it is scaled to the
    identified mass (a mesh at uniform density: its shape, not its mass, is known), its
    ``kind`` (mesh, urdf, json) and ``source`` (the file)."""

    pseudo_inertia: tuple[float, ...]
    scale_to_mass: bool
    kind: str
    source: str

    def __post_init__(self) -> None:
        H = self.H
        if H.shape != (4, 4) or not np.all(np.isfinite(H)):
            raise PriorError(f'Expected a finite 4x4 prior pseudo-inertia, got {H.shape}.')
        if not check_consistency(H, rtol=1e-12).positive_definite:
            p = InertialParameters.from_pseudo_inertia(H) if H[3, 3] != 0 else None
            what = (
                f'mass {p.mass:g} kg, principal moments {p.principal_moments.tolist()}'
                if p
                else 'mass 0'
            )
            raise PriorError(
                f'Expected a prior body whose pseudo-inertia is positive definite, got one '
                f'from {self.source} that is not ({what}).'
            )

    @property
    def H(self) -> NDArray[np.float64]:
        return np.array(self.pseudo_inertia, dtype=np.float64).reshape(4, 4)

    def H0(self, mass: float) -> NDArray[np.float64]:
        """The prior's H for the identified ``mass`` [kg] (scaled when ``scale_to_mass``)."""
        H = self.H
        return H * (mass / H[3, 3]) if self.scale_to_mass and mass > 0 else H

    @classmethod
    def of(
        cls, body: InertialParameters, *, kind: str, source: str, scale: bool = False
    ) -> PriorBody:
        return cls(_flat(body.pseudo_inertia), scale, kind, source)


@dataclass(frozen=True)
class Prior:
    """What is known of the body besides the data (docs/method.md §3.14).

    - ``bounds``: the region the mass lies in (constraints, enforced by the barrier)
    - ``body``: a prior body; the estimate minimises ``J + w D(H || H0)``, ``w = lam sigma2``
    - ``weight``: ``lam`` (dimensionless, > 0), or None: chosen from the data by maximising
      the evidence (M41)
    """

    bounds: Bounds | None = None
    body: PriorBody | None = None
    weight: float | None = None

    def __post_init__(self) -> None:
        if self.weight is not None and not (math.isfinite(self.weight) and self.weight > 0):
            raise PriorError(f'Expected a prior weight > 0 or auto, got {self.weight}.')

    @property
    def empty(self) -> bool:
        return self.bounds is None and self.body is None
