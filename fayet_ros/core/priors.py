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

The shapes of files (a mesh's H, the ellipsoid of its points) are :mod:`fayet_ros.core.geometry`.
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
    'bregman',
    'bregman_hessian',
    'log_wishart_normaliser',
]


#: The largest prior weight the standard deviations credit (M44): a prior body trusted to about
#: 10 % (``1 / 0.1**2``); a uniform-density mesh is a model of the body, not a measurement of
#: it, however much the evidence trusts it where the data are silent (docs/method.md §3.14).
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
