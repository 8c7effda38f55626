"""Prior knowledge of the body's geometry: where its mass must lie, and a prior body
(docs/method.md §3.14).

Symbols (body frame B, SI units; ``<A, B> = tr(A B^T)``):

- ``H`` (4, 4): the Fayet matrix ``∫ [r; 1][r; 1]^T dm`` (:mod:`fayet_ros.inertia`)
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
algorithm). The files themselves are read by :mod:`fayet_ros.prior_files`.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.inertia import InertialParameters, check_consistency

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


def min_volume_ellipsoid(
    points: ArrayLike, *, tol: float = 1e-6, max_iterations: int = 10_000
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(c, A)``: the minimum-volume ellipsoid ``(r - c)^T A (r - c) <= 1`` enclosing the
    points (n, 3), by Khachiyan's algorithm (the barycentric coordinate ascent of Todd &
    Yildirim), stopped when the largest step is below ``tol``, then scaled so that every
    point lies inside (so it encloses them exactly, and is within ``tol`` of the optimum)."""
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 4 or not np.all(np.isfinite(P)):
        raise PriorError(f'Expected at least 4 finite points of shape (n, 3), got {P.shape}.')
    spread = P - P.mean(axis=0)
    if np.linalg.matrix_rank(spread, tol=1e-9 * max(np.abs(spread).max(), 1e-300)) < 3:
        raise PriorError('Expected points that span a volume, got points on a plane or a line.')
    n, d = P.shape
    X = np.concatenate([P, np.ones((n, 1))], axis=1)  # lifted points (n, 4)
    u = np.full(n, 1.0 / n)
    for _ in range(max_iterations):
        V = X.T @ (u[:, None] * X)
        g = np.einsum('ij,ji->i', X, np.linalg.solve(V, X.T))  # x_i^T V^-1 x_i
        j = int(np.argmax(g))
        step = (g[j] - d - 1.0) / ((d + 1.0) * (g[j] - 1.0))
        u = (1.0 - step) * u
        u[j] += step
        if step < tol:
            break
    c = u @ P
    C = (P - c).T @ (u[:, None] * (P - c))
    A = np.linalg.inv(C) / d
    A = A / max(float(np.einsum('ij,jk,ik->i', P - c, A, P - c).max()), 1e-300)
    return c, 0.5 * (A + A.T)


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
    tri = V[F]  # (m, 3, 3): a, b, c of each face
    vol = np.linalg.det(tri) / 6.0  # signed volume of (origin, a, b, c)
    h = np.concatenate([tri, np.ones((tri.shape[0], 3, 1))], axis=2)  # (m, 3, 4)
    origin = np.array([0.0, 0.0, 0.0, 1.0])
    total = h.sum(axis=1) + origin  # Σ of the four homogeneous vertices
    second = np.einsum('mki,mkj->mij', h, h) + np.outer(origin, origin)
    H = np.einsum('m,mij->ij', vol / 20.0, second + np.einsum('mi,mj->mij', total, total))
    if H[3, 3] < 0:
        H = -H
    return density * H


def open_edges(faces: ArrayLike) -> int:
    """How many directed edges of the triangles have no opposite edge: 0 for a closed,
    consistently oriented surface (what the tetrahedra of :func:`mesh_pseudo_inertia` need),
    also when several closed bodies touch along shared faces (a multi-part CAD export)."""
    F = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = int(F.max()) + 1 if F.size else 1
    forward = np.bincount(edges[:, 0] * n + edges[:, 1], minlength=n * n)
    backward = np.bincount(edges[:, 1] * n + edges[:, 0], minlength=n * n)
    return int(np.abs(forward - backward).sum()) // 2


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
    symmetric ones of a :class:`~fayet_ros.layout.Layout` (zero rows for the bias's):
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
