"""The estimate with a prior (docs/method.md §3.14): ``argmin J + w D(H || H0)`` under the
bounding conditions (M42), its weight ``w = lam sigma2`` given or chosen by the evidence (M41).

The problem is solved in the weighted unknowns ``Z' = S Z S`` (M23) of the data-only estimate
it starts from; :class:`~fayet_ros.core.estimator.Estimator` makes one :class:`PriorProblem`
per solve. Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.barrier import ConstrainedResult, Terms, consistent_solve
from fayet_ros.core.layout import Layout
from fayet_ros.core.priors import Prior, bregman, bregman_hessian, log_wishart_normaliser
from fayet_ros.core.solvers import SolverSettings, SymmetricPart
from fayet_ros.core.sums import FayetSums, weight_matrix
from fayet_ros.core.uncertainty import ScoreSums, uncertainty

__all__ = ['PriorProblem', 'PriorResult']

# The evidence of lam is searched on this grid of log10 lam (a cold search; a warm one
# brackets the last lam by _WARM_DECADES decades). Below 1e-2 the prior is flat (2 lam + 5
# degrees of freedom); above 1e8 it fixes H.
_LAM_GRID = tuple(range(-2, 9))
_WARM_DECADES = 1

# the evidence of one lam: (log evidence, the solve at it), warm-started from Z0
_Evidence = Callable[[float, NDArray[np.float64] | None], tuple[float, ConstrainedResult]]


@dataclass(frozen=True)
class PriorResult(SymmetricPart):
    """The estimate with the prior (docs/method.md §3.14), beside the data-only one.

    ``Z``: the estimate (unweighted unknowns); ``H0``: the prior body's H as used (scaled to
    the identified mass for a mesh; None without a body); ``lam``: the weight (dimensionless,
    None without a body), ``w = lam sigma2`` the weight of D in units of J, ``sigma2`` the
    data's noise scale (M43), ``auto``: whether lam was chosen by the evidence,
    ``log_evidence``: its value at lam, ``noise_from``: 'scores' (the sandwich) or
    'residual' (too few blocks: white residuals assumed); ``solves``: barrier solves made,
    ``newton_steps``, ``cg_iterations``: the work of the last one; ``path``: its central
    path's points (unweighted; :attr:`ConstrainedResult.path`), the next window's warm start.
    """

    Z: NDArray[np.float64]
    H0: NDArray[np.float64] | None
    lam: float | None
    w: float
    sigma2: float
    auto: bool
    log_evidence: float
    noise_from: str
    solves: int
    newton_steps: int
    cg_iterations: int
    path: tuple[tuple[float, NDArray[np.float64]], ...] = ()


class PriorProblem:
    """The prior's problem in the weighting ``s`` of the data-only estimate: the weighted
    sums ``sw`` (of the wrench at its clock offset), the data-only estimates (``Z_u`` without
    and ``Z_d`` under H ≻ 0), the bounding conditions and the warm start, all weighted."""

    def __init__(
        self,
        data: FayetSums,
        s: float,
        prior: Prior,
        *,
        layout: Layout,
        solver: SolverSettings,
        Z_unconstrained: NDArray[np.float64],
        Z_data: NDArray[np.float64],
        warm: NDArray[np.float64] | None,
        warm_path: tuple[tuple[float, NDArray[np.float64]], ...] = (),
    ) -> None:
        self.prior, self.layout, self.solver, self.s = prior, layout, solver, s
        S = weight_matrix(s)
        self.S, self.Si = S, weight_matrix(1.0 / s)
        self.sw = data if s == 1.0 else data.weighted(s)
        self.Z_u = S @ Z_unconstrained @ S
        self.Z_d = S @ Z_data @ S
        self.Q = np.zeros((0, 4, 4))
        self.interior: NDArray[np.float64] | None = None
        if prior.bounds is not None:
            self.Q = self.Si @ prior.bounds.Q @ self.Si  # tr(Q H) = tr(Q' H'), Q' = S^-1 Q S^-1
            self.interior = S @ np.array(prior.bounds.interior).reshape(4, 4) @ S
        self.warm = None if warm is None else S @ warm @ S
        self.warm_path = [(mu, S @ Z @ S) for mu, Z in warm_path] if warm is not None else []
        self.solves = 0

    def _solve(
        self,
        Z0: NDArray[np.float64] | None,
        H0w: NDArray[np.float64] | None = None,
        w: float = 0,
        path: list[tuple[float, NDArray[np.float64]]] | None = None,
    ) -> ConstrainedResult:
        self.solves += 1
        terms = (
            Terms(self.Q, self.interior) if H0w is None else Terms(self.Q, self.interior, H0w, w)
        )
        return consistent_solve(
            self.sw, Z0, layout=self.layout, settings=self.solver, unconstrained=self.Z_u,
            terms=terms, path=path or (),
        )  # fmt: skip

    def _unweighted(self, Z: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.layout.project(self.Si @ Z @ self.Si)

    def noise_scale(
        self,
        sums: FayetSums,
        scores: ScoreSums,
        Z_data: NDArray[np.float64],
        N: NDArray[np.float64],
        *,
        lag: float,
    ) -> tuple[float, str]:
        """``sigma2`` (M43): the data's noise scale in J, such that ``N / sigma2``
        matches the precision of the data-only estimate, ``tr(N cov) / n`` with its sandwich
        covariance; with too few blocks for one, from the residual as if white:
        ``J / (3 count)`` (J = 1/2 Σ w |r|^2 over 6 components, w = duration / count; its
        torque and force parts each at least 0)."""
        u = uncertainty(sums, scores, Z_data, force_weight=self.s, lag=lag)
        if u.known:
            sigma2 = float(np.trace(N @ u.cov)) / self.layout.n
            if np.isfinite(sigma2) and sigma2 > 0:
                return sigma2, 'scores'
        # each part a sum of squares: one below 0 is rounding (far along a direction the
        # data do not see, e.g. the second moments at rest, J cancels to its last digits)
        J = sum(max(part, 0.0) for part in self.sw.J_parts(self.Z_d))
        J = max(J, 1e-300 * max(self.sw.c, 1e-300))
        return J / (3.0 * max(sums.count, 1)), 'residual'

    def bounds_only(self) -> PriorResult:
        """The bounds alone: constraints, no weight."""
        c = self._solve(self.warm if self.warm is not None else self.Z_d, path=self.warm_path)
        return PriorResult(
            self._unweighted(c.Z), None, None, 0.0, math.nan, False, math.nan, '', self.solves,
            c.newton_steps, c.cg_iterations,
            tuple((mu, self.Si @ Z @ self.Si) for mu, Z in c.path),
        )  # fmt: skip

    def with_body(
        self,
        H0: NDArray[np.float64],
        N: NDArray[np.float64],
        sigma2: float,
        noise_from: str,
        *,
        around: float | None,
    ) -> PriorResult:
        """With the prior body ``H0``: at the prior's weight when given, else at the lam of
        the greatest evidence, searched on the whole grid (``around`` None) or around the
        lam ``around``. ``N``: the data's normal equations, ``sigma2`` their noise scale."""
        H0w = self.S @ H0 @ self.S
        basis = self.layout.basis

        def at(lam: float, Z0: NDArray[np.float64] | None) -> tuple[float, ConstrainedResult]:
            c = self._solve(Z0, H0w, lam * sigma2)
            H = self.Si @ c.H @ self.Si
            # log evidence (Laplace) (M41): -J/sigma2 - lam D - 1/2 log det A - log Z(lam)
            A = N / sigma2 + lam * bregman_hessian(H, basis)
            logdet = np.linalg.slogdet(A)[1]
            value = (
                -self.sw.J(c.Z) / sigma2
                - lam * bregman(H, H0)
                - 0.5 * logdet
                - log_wishart_normaliser(lam)
            )
            return float(value), c

        weight = self.prior.weight
        if weight is not None:
            lam = weight
            value, best = at(lam, self.warm)
        else:
            lam, value, best = search_lam(at, self.warm, around)
        return PriorResult(
            self._unweighted(best.Z), H0, lam, lam * sigma2, sigma2, weight is None, value,
            noise_from, self.solves, best.newton_steps, best.cg_iterations,
        )  # fmt: skip


def search_lam(
    at: _Evidence, warm: NDArray[np.float64] | None, around: float | None
) -> tuple[float, float, ConstrainedResult]:
    """``(lam, log evidence, solve)`` of the greatest evidence: on the grid of decades (all
    of it when ``around`` is None, else the decades next to ``around``), walked on from a
    bracket's edge, then refined at the vertex of a parabola."""
    found: dict[float, tuple[float, ConstrainedResult]] = {}
    Z0 = warm
    for g in _grid(around):  # upwards, each solve warm-started from the one before
        found[g] = at(10.0**g, Z0)
        Z0 = found[g][1].Z
    g_best = _walk_to_interior(at, found)
    g_best = _refine(at, found, g_best)
    value, best = found[g_best]
    return 10.0**g_best, value, best


def _grid(around: float | None) -> list[float]:
    lo, hi = float(_LAM_GRID[0]), float(_LAM_GRID[-1])
    if around is None:
        return [float(g) for g in _LAM_GRID]
    centre = min(max(round(math.log10(around)), lo), hi)
    return [centre + d for d in range(-_WARM_DECADES, _WARM_DECADES + 1) if lo <= centre + d <= hi]


def _best(found: dict[float, tuple[float, ConstrainedResult]]) -> float:
    return max(found, key=lambda g: found[g][0])


def _walk_to_interior(at: _Evidence, found: dict[float, tuple[float, ConstrainedResult]]) -> float:
    """A bracket whose best is at its edge goes on that way, a decade at a time, until the
    best is inside or at the grid's end (where the cold search would have found it)."""
    lo, hi = float(_LAM_GRID[0]), float(_LAM_GRID[-1])
    g_best = _best(found)
    while True:
        if g_best == max(found) and g_best < hi:
            g = g_best + 1.0
        elif g_best == min(found) and g_best > lo:
            g = g_best - 1.0
        else:
            return g_best
        found[g] = at(10.0**g, found[g_best][1].Z)
        g_best = _best(found)


def _refine(
    at: _Evidence, found: dict[float, tuple[float, ConstrainedResult]], g_best: float
) -> float:
    """The vertex of the parabola through the best decade and its neighbours (the evidence
    is smooth in log lam), kept within them."""
    if not (g_best - 1.0 in found and g_best + 1.0 in found):
        return g_best
    f = [found[g_best + d][0] for d in (-1.0, 0.0, 1.0)]
    curvature = f[0] - 2.0 * f[1] + f[2]
    if not curvature < 0:
        return g_best
    g = g_best + float(np.clip(0.5 * (f[0] - f[2]) / curvature, -1.0, 1.0))
    found[g] = at(10.0**g, found[g_best][1].Z)
    return _best(found)
