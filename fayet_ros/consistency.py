"""Physically consistent identification: the least-squares H under the constraint H ≻ 0.

H ≻ 0 is exactly the condition for (m, c, I) to belong to a real mass distribution; it
implies m > 0 and the triangle inequality of the central principal moments (seed, section
2: ``H = ∫ [r; 1][r; 1]^T dm``). The constrained problem ``min J(H) s.t. H ≻ 0`` is convex;
it is solved here by a log-det barrier and Newton's method, numpy only (no SDP solver):

    F_mu(H) = J(H) - mu log det H,     grad F_mu = L(H) - B - mu H^-1
    Newton step D:  L(D) + mu H^-1 D H^-1 = -grad F_mu(H)

and each Newton system is solved by the seed's conjugate gradients
(:func:`fayet_ros.estimator.solve_symmetric`) — the same algorithm as the unconstrained
solve, on a different self-adjoint positive map. ``mu`` falls by a factor 10 per outer
iteration, down to ``mu_final`` relative to ``c`` (the scale of J); the duality gap of the
barrier, ``4 mu``, bounds how far J is above its constrained minimum.

When the unconstrained minimiser is already positive definite it is returned unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.estimator import FayetSums, SolverSettings, conjugate_gradient, solve_symmetric
from fayet_ros.inertia import check_consistency

__all__ = ['ConstrainedResult', 'consistent_solve']


@dataclass(frozen=True)
class ConstrainedResult:
    """``H``: the consistent estimate; ``H_unconstrained``: the plain least-squares one;
    ``active``: whether the constraint changed anything; ``distance``: relative Frobenius
    distance between the two; ``J_increase``: relative increase of J paid for consistency;
    ``newton_steps``, ``cg_iterations``: work done."""

    H: NDArray[np.float64]
    H_unconstrained: NDArray[np.float64]
    active: bool
    distance: float
    J_increase: float
    newton_steps: int
    cg_iterations: int


def _logdet(H: NDArray[np.float64]) -> float | None:
    """log det H, or None if H is not positive definite."""
    try:
        C = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return None
    return 2.0 * float(np.log(np.diag(C)).sum())


# Smallest eigenvalue of a published H relative to its largest. A real body reaches 1e-7 (a
# 1 mm plate on a 15 cm tool); below 1e-10 the barrier's Newton systems lose all precision.
_FLOOR = 1e-10


def _floored(H: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    if w[0] >= _FLOOR * w[-1]:
        return 0.5 * (H + H.T)
    return (V * np.maximum(w, _FLOOR * w[-1])) @ V.T


def _interior_start(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """A positive definite matrix near H: eigenvalues lifted to a small positive floor."""
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    scale = max(float(np.abs(w).max()), 1e-12)
    w = np.maximum(w, 1e-3 * scale)
    return (V * w) @ V.T


def consistent_solve(
    sums: FayetSums,
    H0: ArrayLike | None = None,
    *,
    settings: SolverSettings = SolverSettings(),
    mu_final: float = 1e-9,
    unconstrained: NDArray[np.float64] | None = None,
) -> ConstrainedResult:
    """``argmin J(H) s.t. H ≻ 0``, warm-started from ``H0`` (and from ``unconstrained``, the
    plain least-squares solution, if already known)."""
    if unconstrained is None:
        unconstrained = conjugate_gradient(sums, H0, settings=settings).H
    H_u = 0.5 * (unconstrained + unconstrained.T)
    if check_consistency(H_u).positive_definite:
        return ConstrainedResult(H_u, H_u, False, 0.0, 0.0, 0, 0)
    J_u = sums.J(H_u)
    scale = max(sums.c, 1e-300)
    start = None if H0 is None else 0.5 * (np.asarray(H0) + np.asarray(H0).T)
    if start is None or _logdet(start) is None:
        start = _interior_start(H_u)
        mu = 1e-2 * scale
    else:
        # warm start (the last window's consistent H): already near the central path's end
        mu = 1e3 * mu_final * scale
    H = start
    newton, cg_total = 0, 0
    inner = SolverSettings(rtol=1e-10, max_iterations=settings.max_iterations)
    while True:
        for _ in range(50):  # Newton on F_mu
            w, V = np.linalg.eigh(H)
            if w[0] <= _FLOOR * w[-1]:
                break  # at the numerical boundary: no barrier step is meaningful
            Hinv = (V / w) @ V.T
            grad = sums.gradient(H) - mu * Hinv

            def hessian(D: NDArray[np.float64], Hinv: NDArray = Hinv, mu: float = mu) -> NDArray:
                return sums.L(D) + mu * (Hinv @ D @ Hinv)

            step = solve_symmetric(hessian, -grad, settings=inner)
            cg_total += step.iterations
            newton += 1
            D = 0.5 * (step.H + step.H.T)
            decrement = float(-np.tensordot(grad, D, axes=2))  # Newton decrement^2
            # backtracking: stay positive definite, decrease F_mu (Armijo)
            F0 = sums.J(H) - mu * _logdet(H)
            t = 1.0
            while t > 1e-12:
                cand = H + t * D  # symmetric: Cholesky reads one triangle only
                ld = _logdet(cand)
                if ld is not None and sums.J(cand) - mu * ld <= F0 - 0.25 * t * decrement:
                    break
                t *= 0.5
            H = cand if t > 1e-12 else H
            if decrement <= 1e-12 * scale or t <= 1e-12:
                break
        if mu <= mu_final * scale:
            break
        mu *= 0.1
    H = _floored(H)
    J_c = sums.J(H)
    distance = float(np.linalg.norm(H - H_u) / max(np.linalg.norm(H), 1e-300))
    return ConstrainedResult(
        H, H_u, True, distance, float((J_c - J_u) / max(abs(J_u), 1e-300)), newton, cg_total
    )
