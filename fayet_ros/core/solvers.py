"""Solvers of the identification: the paper's conjugate gradients, and the least-squares H
under the constraint H ≻ 0 (docs/method.md §3.6, §3.8, §3.12).

Symbols: ``Z = H + K`` the unknowns in the subspace of a :class:`~fayet_ros.core.layout.Layout`
(H symmetric, K the antisymmetric bias), ``J(Z) = 1/2 <Z, L(Z)> - <B, Z> + c`` with the
running sums of :class:`~fayet_ros.core.sums.FayetSums`, ``<A, B> = tr(A B^T)``.

- :func:`conjugate_gradient`: the paper's steps 0-3 (section 4) for ``min 1/2 <Z, L(Z)> -
  <B, Z>`` for any self-adjoint positive map L on the subspace; in exact arithmetic it ends
  after at most n iterations (the dimension: 10, or 16 with bias).
- :func:`consistent_solve`: ``argmin J(Z) s.t. H ≻ 0``. H ≻ 0 is exactly the condition for
  (m, c, I) to belong to a real mass distribution (the paper's section 2; Wensing, Kim &
  Slotine 2017); it implies m > 0 and the triangle inequality of the principal moments. The
  problem is convex; it is solved by a log-det barrier (M26)-(M27)::

      F_mu(Z) = J(Z) - mu log det H
      grad F_mu = grad J(Z) - mu H^-1              (H^-1 in the symmetric part)
      Newton step D:  L(D) + mu H^-1 sym(D) H^-1 = -grad F_mu(Z)

  each Newton system solved by the same conjugate gradients on a different self-adjoint
  positive map. ``mu`` falls by a factor 10 per outer iteration, down to ``mu_final``
  relative to ``c`` (the scale of J); the duality gap of the barrier, ``4 mu``, bounds how
  far J is above its constrained minimum. When the unconstrained minimiser is already
  positive definite it is returned unchanged.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import check_consistency
from fayet_ros.core.layout import INERTIAL, Layout
from fayet_ros.core.sums import FayetSums, inner

__all__ = [
    'SolverSettings',
    'CGResult',
    'conjugate_gradient',
    'solve',
    'jacobi',
    'direct_solve',
    'LagResult',
    'solve_with_lag',
    'ConstrainedResult',
    'Terms',
    'NO_TERMS',
    'consistent_solve',
]

Map = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class SolverSettings:
    """Stopping rule of the conjugate gradients: ``|G| <= rtol |B| + atol`` or ``max_iterations``,
    the norms those of the preconditioner's metric (``|G|^2 = <G, M^-1 G>``).

    ``restart``: the search direction is reset to ``-G`` every ``restart`` iterations; None
    (default) = the dimension of the layout's space, after which CG has converged in exact
    arithmetic. ``precondition``: run CG on the unit-diagonal normal matrix (:func:`jacobi`);
    False: the paper's plain CG.
    """

    rtol: float = 1e-9
    atol: float = 0.0
    max_iterations: int = 60
    restart: int | None = None
    precondition: bool = True

    def __post_init__(self) -> None:
        if not (self.rtol >= 0 and self.atol >= 0 and self.rtol + self.atol > 0):
            raise ValueError(
                f'Expected rtol, atol >= 0 and not both 0, got {self.rtol}, {self.atol}.'
            )
        if self.max_iterations < 1 or (self.restart is not None and self.restart < 1):
            raise ValueError(
                'Expected max_iterations, restart >= 1, '
                f'got {self.max_iterations}, {self.restart}.'
            )


@dataclass(frozen=True)
class CGResult:
    """Outcome of :func:`conjugate_gradient`: the solution ``Z`` (its symmetric part ``H``)."""

    Z: NDArray[np.float64]
    iterations: int
    gradient_norm: float
    converged: bool

    @property
    def H(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z + self.Z.T)


def conjugate_gradient(
    L: Map,
    B: NDArray[np.float64],
    Z0: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
    precondition: Map | None = None,
) -> CGResult:
    """The paper's conjugate gradients (section 4, steps 0-3) for ``min 1/2 <Z, L(Z)> - <B, Z>``
    over the layout's subspace, warm-started from ``Z0`` (None: the zero matrix).

    ``precondition``: ``Y = M^-1 G`` for a self-adjoint positive M (None: the identity, the
    paper's algorithm exactly). With M, the steps are those of the paper in the scalar product
    ``<A, M B>``: the direction follows ``Y`` instead of ``G``, and ``gamma_p`` is
    ``<G_{p+1}, Y_{p+1} - Y_p> / <G_p, Y_p>``.
    """
    project = layout.project
    Z = np.zeros((4, 4)) if Z0 is None else np.array(Z0, dtype=np.float64)
    if Z.shape != (4, 4) or not np.all(np.isfinite(Z)):
        raise ValueError(f'Expected a finite (4, 4) initial Z0, got shape {Z.shape}.')
    Z, B = project(Z), project(B)
    M = precondition or (lambda G: G)
    restart = settings.restart or layout.n
    # the stopping rule in the norm of M^-1 (with the Jacobi preconditioner: the error in the
    # unit-diagonal normal matrix, alike for every parameter whatever its unit)
    eps = settings.rtol * np.sqrt(inner(B, M(B))) + settings.atol
    # Step 0: G_0 = grad J(Z_0) = L(Z_0) - B, D_0 = -G_0 (preconditioned: -M^-1 G_0)
    G = project(L(Z)) - B
    Y = M(G)
    gy = inner(G, Y)
    D = -Y
    p = 0
    while np.sqrt(gy) > eps and p < settings.max_iterations:
        # Step 1: mu_p = -<G_p, D_p> / <D_p, L(D_p)>  (exact line search, the paper's remark 1)
        LD = project(L(D))
        curvature = inner(D, LD)
        if not curvature > 0.0:
            break  # direction of zero curvature: the data do not determine Z along D
        mu = -inner(G, D) / curvature
        # Step 2: Z_{p+1} = Z_p + mu_p D_p, G_{p+1} = grad J(Z_{p+1})
        # (recomputed from Z, not updated, so that rounding does not accumulate)
        Z = Z + mu * D
        G_next = project(L(Z)) - B
        Y_next = M(G_next)
        p += 1
        # Step 3: gamma_p = <G_{p+1}, G_{p+1} - G_p> / <G_p, G_p>, D_{p+1} = -G_{p+1} + gamma_p D_p
        if p % restart == 0:
            D = -Y_next
        else:
            gamma_p = max(inner(G_next, Y_next - Y) / gy, 0.0)
            D = -Y_next + gamma_p * D
        G, Y = G_next, Y_next
        gy = inner(G, Y)
    g = float(np.sqrt(gy))
    return CGResult(Z, p, g, bool(g <= eps))


def jacobi(diagonal: NDArray[np.float64], layout: Layout) -> Map:
    """The Jacobi preconditioner of a map whose normal matrix in the layout's coordinates
    has this diagonal: ``Y = Σ_a <E_a, G> / N_aa E_a``, which makes CG run on the
    unit-diagonal normal matrix (the bias and the inertia differ by orders of magnitude in
    curvature: unpreconditioned, CG with the bias needs 25-40 iterations and stops 1e-5
    short of the solution; with it 15, to 1e-9)."""
    E = layout.basis.reshape(layout.n, 16)
    d = np.where(diagonal > 0, diagonal, 1.0)

    def apply(G: NDArray[np.float64]) -> NDArray[np.float64]:
        # Σ_a <E_a, G> / N_aa E_a, as two small matrix products
        return (((E @ G.reshape(16)) / d) @ E).reshape(4, 4)

    return apply


def _dense_map(A: NDArray[np.float64], layout: Layout) -> Map:
    """The self-adjoint map D -> M(D) whose normal matrix in the layout's coordinates is A
    (``<E_a, M(E_b)> = A_ab``): ``M(D) = Σ_a (A x)_a / <E_a, E_a> E_a`` with x the
    coordinates of D (the basis is orthogonal, not orthonormal: an off-diagonal or bias
    basis matrix has ``<E, E> = 2``)."""
    E = layout.basis.reshape(layout.n, 16)
    gram = np.einsum('ai,ai->a', E, E)
    # x = coordinates of D (<E_a, D> / <E_a, E_a> for D in the subspace), then M(D)
    left = (A / gram[:, None] / gram[None, :]) @ E

    def apply(D: NDArray[np.float64]) -> NDArray[np.float64]:
        return ((E @ D.reshape(16)) @ left).reshape(4, 4)

    return apply


def solve(
    sums: FayetSums,
    Z0: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
) -> CGResult:
    """Minimise J of ``sums`` over the layout's subspace by :func:`conjugate_gradient`,
    preconditioned by the diagonal of the normal matrix when ``settings.precondition``."""
    precondition = None
    if settings.precondition:
        precondition = jacobi(np.diag(sums.normal_equations(layout)[0]), layout)
    return conjugate_gradient(
        sums.L, sums.B, Z0, layout=layout, settings=settings, precondition=precondition
    )


@dataclass(frozen=True)
class LagResult:
    """Outcome of :func:`solve_with_lag`: ``result`` the solution at the estimated ``lag``
    [s] (its ``Z``), ``Z1`` the response of Z to the lag (a warm start for the next solve),
    ``information`` the curvature of J in the lag once Z follows (0: not determined)."""

    result: CGResult
    lag: float
    Z1: NDArray[np.float64]
    information: float


def solve_with_lag(
    sums: FayetSums,
    Z0: ArrayLike | None = None,
    Z1: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
    max_lag: float = 0.05,
) -> LagResult:
    """Minimise ``J(Z, d)`` of the wrench taken ``d`` seconds later (docs/method.md §3.15):
    ``J(Z, d) = 1/2 <Z, L Z> - <B + d B_d, Z> + c + 2 d e + d^2 a`` (M52). Z is linear in d,
    ``Z = Z_0 + d Z_1`` with ``L Z_0 = B`` and ``L Z_1 = B_d`` — two solves by the same
    conjugate gradients — and then (the Schur complement of d)

        d = (<B_d, Z_0> - 2 e) / (2 a - <B_d, Z_1>)                                  (M53)

    clipped to ``max_lag``. ``Z0``, ``Z1``: warm starts."""
    precondition = None
    if settings.precondition:
        precondition = jacobi(np.diag(sums.normal_equations(layout)[0]), layout)

    def cg(B: NDArray[np.float64], start: ArrayLike | None) -> CGResult:
        return conjugate_gradient(
            sums.L, B, start, layout=layout, settings=settings, precondition=precondition
        )

    B_d = layout.project(sums.B_lag)
    r0, r1 = cg(sums.B, Z0), cg(B_d, Z1)
    information = 2.0 * sums.a - inner(B_d, r1.Z)
    lag = 0.0
    if information > 1e-12 * max(sums.a, 1e-300):
        lag = (inner(B_d, r0.Z) - 2.0 * sums.e) / information
        lag = float(np.clip(lag, -max_lag, max_lag))
    Z = r0.Z + lag * r1.Z
    result = CGResult(Z, r0.iterations + r1.iterations, r0.gradient_norm, r0.converged)
    return LagResult(result, lag, r1.Z, max(float(information), 0.0))


def direct_solve(sums: FayetSums, layout: Layout = INERTIAL) -> NDArray[np.float64]:
    """Z from the normal equations ``N x = b`` by a dense solve. Test oracle only."""
    N, b = sums.normal_equations(layout)
    return layout.unpack(np.linalg.solve(N, b))


# ---------------------------------------------------------------------------- H ≻ 0


@dataclass(frozen=True)
class ConstrainedResult:
    """``Z``: the consistent estimate (``H`` its symmetric part); ``Z_unconstrained``: the
    plain least-squares one; ``active``: whether the constraint changed anything;
    ``distance``: relative Frobenius distance between the two H; ``J_increase``: relative
    increase of J paid for consistency; ``newton_steps``, ``cg_iterations``: work done."""

    Z: NDArray[np.float64]
    Z_unconstrained: NDArray[np.float64]
    active: bool
    distance: float
    J_increase: float
    newton_steps: int
    cg_iterations: int

    @property
    def H(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z + self.Z.T)

    @property
    def H_unconstrained(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z_unconstrained + self.Z_unconstrained.T)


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
# Relative eigenvalue floor of the barrier's cold start (an interior point near the
# unconstrained H)
_INTERIOR = 1e-3
_NEWTON_STEPS = 50  # per barrier parameter, at most
_MU_START = 1e-2  # barrier parameter of a cold start, relative to c
_MU_WARM = 1e3  # ... of a warm start, relative to mu_final


def _sym(Z: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (Z + np.swapaxes(Z, -1, -2))


def _with_H(Z: NDArray[np.float64], H: NDArray[np.float64]) -> NDArray[np.float64]:
    """Z with its symmetric part replaced by H (the bias part kept)."""
    return Z - _sym(Z) + H


def _floored(H: NDArray[np.float64]) -> NDArray[np.float64]:
    w, V = np.linalg.eigh(_sym(H))
    if w[0] >= _FLOOR * w[-1]:
        return _sym(H)
    return (V * np.maximum(w, _FLOOR * w[-1])) @ V.T


def _at_floor(H: NDArray[np.float64]) -> bool:
    """Whether H's smallest eigenvalue is at the floor below which no barrier step is
    taken (relative to its largest)."""
    w = np.linalg.eigvalsh(H)
    return bool(w[0] <= _FLOOR * w[-1])


def _inside(H: NDArray[np.float64], terms: Terms) -> NDArray[np.float64]:
    """H, moved towards the interior body of the same mass (a convex combination: still
    ≻ 0) just enough that every ``tr(Q_k H) >= 0`` holds again where the eigenvalue floor
    broke one (a 9 g ruler pressed against its 2 mm slab: -3.7e-15 kg m^2; the move is of
    that order)."""
    if terms.interior is None or not terms.Q.shape[0]:
        return H
    t = np.einsum('kij,ij->k', terms.Q, H)
    if np.all(t >= 0) or not H[3, 3] > 0:
        return H
    P = (H[3, 3] / terms.interior[3, 3]) * terms.interior
    t_in = np.einsum('kij,ij->k', terms.Q, P)
    out = t < 0
    share = min(2.0 * float(np.max(-t[out] / (t_in[out] - t[out]))), 1.0)
    return (1.0 - share) * H + share * P


def _interior_start(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """A positive definite matrix near H: eigenvalues lifted to a small positive floor."""
    w, V = np.linalg.eigh(_sym(H))
    scale = max(float(np.abs(w).max()), 1e-12)
    w = np.maximum(w, _INTERIOR * scale)
    return (V * w) @ V.T


@dataclass(frozen=True)
class Terms:
    """The terms added to J (docs/method.md §3.14), in the coordinates being solved (the
    weighted ones of (M23): ``Q' = S^-1 Q S^-1``, ``H0' = S H0 S``, ``interior' = S H S``).

    - ``Q`` (k, 4, 4): bounding conditions ``tr(Q_k H) >= 0``, each a barrier term
      ``-mu log tr(Q_k H)``; ``interior``: H per unit mass of a body strictly inside them
    - ``H0`` (4, 4), ``weight`` w >= 0: the Bregman term ``w D(H || H0)`` (w = 0: none)
    """

    Q: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))
    interior: NDArray[np.float64] | None = None
    H0: NDArray[np.float64] | None = None
    weight: float = 0.0

    @property
    def regularised(self) -> bool:
        return self.H0 is not None and self.weight > 0

    def feasible(self, H: NDArray[np.float64]) -> bool:
        """H ≻ 0 and every bounding condition strictly positive."""
        return _logdet(H) is not None and bool(np.all(np.einsum('kij,ij->k', self.Q, H) > 0))


NO_TERMS = Terms()


def _start(Z_u: NDArray[np.float64], terms: Terms, layout: Layout) -> NDArray[np.float64]:
    """A strictly feasible start near the unconstrained Z_u: its H lifted to H ≻ 0, then
    moved towards the uniform body of the bounds (of the same mass) until inside them."""
    H = _interior_start(_sym(Z_u))
    if terms.feasible(H) or terms.interior is None:
        return _with_H(Z_u, H)
    mass = abs(float(Z_u[3, 3])) or 1.0
    inside = mass * terms.interior
    margin = 1e-3 * np.einsum('kij,ij->k', terms.Q, inside)
    for theta in 0.5 ** np.arange(1, 30):  # H_theta = (1 - theta) inside + theta H
        cand = (1.0 - theta) * inside + theta * H
        if _logdet(cand) is not None and np.all(np.einsum('kij,ij->k', terms.Q, cand) > margin):
            return _with_H(Z_u, cand)
    return _with_H(Z_u, inside)


def consistent_solve(
    sums: FayetSums,
    Z0: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
    mu_final: float = 1e-9,
    unconstrained: NDArray[np.float64] | None = None,
    terms: Terms = NO_TERMS,
) -> ConstrainedResult:
    """``argmin J(Z) + w D(H || H0) s.t. H = sym(Z) ≻ 0 and tr(Q_k H) >= 0`` (the terms
    only when given), warm-started from ``Z0`` when it is strictly feasible (and from
    ``unconstrained``, the plain least-squares solution, if already known). Without a prior
    body, an unconstrained solution that satisfies every condition is returned unchanged."""
    project = layout.project
    if unconstrained is None:
        unconstrained = solve(sums, Z0, layout=layout, settings=settings).Z
    Z_u = project(unconstrained)
    Q, k = terms.Q, terms.Q.shape[0]
    H_u = _sym(Z_u)
    inside = bool(np.all(np.einsum('kij,ij->k', Q, H_u) > 0))
    if not terms.regularised and inside and check_consistency(H_u).positive_definite:
        return ConstrainedResult(Z_u, Z_u, False, 0.0, 0.0, 0, 0)
    J_u = sums.J(Z_u)
    scale = max(sums.c, 1e-300)
    w = terms.weight if terms.regularised else 0.0
    H0inv = np.linalg.inv(terms.H0) if terms.regularised else np.zeros((4, 4))  # type: ignore[arg-type]
    start = None if Z0 is None else project(np.asarray(Z0, dtype=np.float64))
    if start is None or not terms.feasible(_sym(start)) or _at_floor(_sym(start)):
        # (a start at the eigenvalue floor, e.g. the last estimate of a thin body, would
        # stop the Newton steps before the first: a warm-started search of a prior's
        # weight then judged every weight at that start and chose the smallest)
        start = _start(Z_u, terms, layout)
        mu = _MU_START * scale
    else:
        # warm start (the last window's consistent Z): already near the central path's end
        mu = _MU_WARM * mu_final * scale
    if not k and w >= mu:
        # the Bregman term's own -w log det H keeps H ≻ 0 (and is stronger than the
        # barrier would be): no barrier, one Newton solve
        mu = mu_final = 0.0
    Z = start
    newton, cg_total = 0, 0
    inner_settings = SolverSettings(rtol=1e-10, max_iterations=settings.max_iterations)
    N = sums.normal_equations(layout)[0]
    sym_basis = _sym(layout.basis)
    QE = np.einsum('kij,aij->ka', Q, sym_basis)  # <Q_k, E_a>

    def F(Zc: NDArray, mu: float) -> float | None:
        # F = J + w (tr(H0^-1 H) - log det H) - mu log det H - mu Σ log tr(Q_k H) (M42)
        Hc = _sym(Zc)
        ld = _logdet(Hc)
        t = np.einsum('kij,ij->k', Q, Hc)
        if ld is None or np.any(t <= 0):
            return None
        return sums.J(Zc) + w * (inner(H0inv, Hc) - ld) - mu * ld - mu * float(np.log(t).sum())

    while True:
        for _ in range(_NEWTON_STEPS):  # Newton on F_mu
            H = _sym(Z)
            wH, V = np.linalg.eigh(H)
            if wH[0] <= _FLOOR * wH[-1]:
                break  # at the numerical boundary: no barrier step is meaningful
            Hinv = (V / wH) @ V.T
            t = np.einsum('kij,ij->k', Q, H)
            # grad F = grad J + w H0^-1 - (w + mu) H^-1 - mu Σ Q_k / t_k
            grad = sums.gradient(Z, layout) + layout.project(
                w * H0inv - (w + mu) * Hinv - mu * np.tensordot(1.0 / t, Q, axes=1)
            )
            # The Newton map as a matrix in the layout's coordinates (M42), built once per
            # step: A = N + (w + mu) <E_a, H^-1 E_b H^-1> + mu Σ_k <Q_k, E_a><Q_k, E_b> / t_k^2
            # (N_ab = <E_a, L(E_b)>); CG then applies it as a 16x16 product, not through the
            # sums' 4x4x4x4 Q (8x faster)
            HE = Hinv @ sym_basis
            A = N + (w + mu) * np.einsum('aij,bji->ab', HE, HE)
            if k:
                A = A + (QE.T * (mu / t**2)) @ QE
            hessian = _dense_map(A, layout)
            precondition = jacobi(np.diag(A), layout) if settings.precondition else None
            step = conjugate_gradient(
                hessian, -grad, layout=layout, settings=inner_settings, precondition=precondition
            )
            cg_total += step.iterations
            newton += 1
            D = project(step.Z)
            decrement = -inner(grad, D)  # Newton decrement^2
            if decrement <= 1e-12 * scale:
                break  # converged: a line search could only fail on rounding (40 halvings)
            # backtracking: stay feasible, decrease F_mu (Armijo)
            F0 = F(Z, mu)
            assert F0 is not None  # Z is strictly feasible here
            t_step = 1.0
            while t_step > 1e-12:
                cand = Z + t_step * D
                Fc = F(cand, mu)
                if Fc is not None and Fc <= F0 - 0.25 * t_step * decrement:
                    break
                t_step *= 0.5
            Z = cand if t_step > 1e-12 else Z
            if decrement <= 1e-12 * scale or t_step <= 1e-12:
                break
        if mu == 0.0 or (mu <= mu_final * scale and not (w > 0 and not k)):
            break
        # with the Bregman term alone, the path ends at mu = 0: its -w log det H is the
        # only barrier left (a light tool's exact data would feel even mu_final)
        mu = 0.0 if mu <= mu_final * scale else 0.1 * mu
    Z = _with_H(Z, _inside(_floored(_sym(Z)), terms))
    J_c = sums.J(Z)
    H, H_u = _sym(Z), _sym(Z_u)
    distance = float(np.linalg.norm(H - H_u) / max(np.linalg.norm(H), 1e-300))
    return ConstrainedResult(
        Z, Z_u, True, distance, float((J_c - J_u) / max(abs(J_u), 1e-300)), newton, cg_total
    )
