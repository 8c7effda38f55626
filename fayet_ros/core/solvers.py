"""The paper's conjugate gradients and the solves built on them: J minimised over a layout's
subspace, with the wrench's clock offset, and a dense solve as the tests' oracle
(docs/method.md §3.6, §3.12, §3.15). The H ≻ 0 barrier is :mod:`fayet_ros.core.barrier`.

Symbols: ``Z = H + K`` the unknowns in the subspace of a :class:`~fayet_ros.core.layout.Layout`
(H symmetric, K the antisymmetric bias), ``J(Z) = 1/2 <Z, L(Z)> - <B, Z> + c`` with the
running sums of :class:`~fayet_ros.core.sums.FayetSums`, ``<A, B> = tr(A B^T)``.
:func:`conjugate_gradient` is the paper's steps 0-3 (section 4) for any self-adjoint positive
map L on the subspace; in exact arithmetic it ends after at most n iterations (the dimension:
10, or 16 with bias). It is the documented reference: :func:`solve`, :func:`solve_with_lag`
and the barrier run the same steps by :func:`matrix_cg` on the window's operator assembled
once as the small dense normal matrix ``N_ab = <E_a, L(E_b)>`` (n x n), in the layout's
coordinates x (``Z = Σ x_a E_a``): ``<E_a, G> = (N x - b)_a`` and ``<D, L(D)> = d^T N d``,
the scalar products of the 4x4 form being those of the coordinates in the metric of the
basis (``<E_a, E_a>``: 1 or 2).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.layout import INERTIAL, Layout
from fayet_ros.core.sums import FayetSums, inner

__all__ = [
    'SolverSettings',
    'CGResult',
    'SymmetricPart',
    'conjugate_gradient',
    'matrix_cg',
    'solve',
    'jacobi',
    'direct_solve',
    'LagResult',
    'solve_with_lag',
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


class SymmetricPart:
    """A result whose unknowns ``Z`` (4, 4) hold the Fayet matrix as their symmetric part."""

    Z: NDArray[np.float64]

    @property
    def H(self) -> NDArray[np.float64]:
        return 0.5 * (self.Z + self.Z.T)


@dataclass(frozen=True)
class CGResult(SymmetricPart):
    """Outcome of :func:`conjugate_gradient`: the solution ``Z`` (its symmetric part ``H``)."""

    Z: NDArray[np.float64]
    iterations: int
    gradient_norm: float
    converged: bool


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


def matrix_cg(
    N: NDArray[np.float64],
    b: NDArray[np.float64],
    x0: NDArray[np.float64] | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
    precondition: bool | None = None,
) -> CGResult:
    """:func:`conjugate_gradient` on ``1/2 x^T N x - b^T x`` in the layout's coordinates,
    step for step: the same ``mu_p``, ``gamma_p``, restarts and stopping rule, with L applied
    as the (n, n) product ``N d`` instead of through the 4x4 sums. ``x0``: the warm start's
    coordinates (None: zero); ``precondition``: the Jacobi preconditioner of
    :func:`jacobi` (None: ``settings.precondition``), else the paper's plain CG (whose
    ``M^-1 G`` is G itself: coordinates ``r / <E_a, E_a>``)."""
    n = layout.n
    if N.shape != (n, n) or b.shape != (n,):
        raise ValueError(f'Expected N ({n}, {n}) and b ({n},), got {N.shape}, {b.shape}.')
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=np.float64)
    if x.shape != (n,) or not np.all(np.isfinite(x)):
        raise ValueError(f'Expected a finite ({n},) initial x0, got shape {x.shape}.')
    use_jacobi = settings.precondition if precondition is None else precondition
    if use_jacobi:
        diagonal = np.diag(N)
        m = np.where(diagonal > 0, diagonal, 1.0)
    else:
        m = _gram(layout)
    restart = settings.restart or n
    eps = settings.rtol * math.sqrt(b @ (b / m)) + settings.atol
    dot = np.dot  # the loop's scalar products on (n,) vectors, as Python floats
    # Step 0: r = <E_a, G_0>, y the coordinates of M^-1 G_0, d those of D_0
    r = N @ x - b
    y = r / m
    gy = float(dot(r, y))
    d = -y
    p = 0
    while math.sqrt(gy) > eps and p < settings.max_iterations:
        # Step 1: mu_p = -<G_p, D_p> / <D_p, L(D_p)>
        curvature = float(dot(d, N @ d))
        if not curvature > 0.0:
            break  # direction of zero curvature: the data do not determine Z along D
        mu = -float(dot(r, d)) / curvature
        # Step 2: x_{p+1} = x_p + mu_p d_p, the gradient recomputed from x
        x = x + mu * d
        r_next = N @ x - b
        y_next = r_next / m
        p += 1
        # Step 3: gamma_p, d_{p+1}
        if p % restart == 0:
            d = -y_next
        else:
            gamma_p = max(float(dot(r_next, y_next - y)) / gy, 0.0)
            d = -y_next + gamma_p * d
        r, y = r_next, y_next
        gy = float(dot(r, y))
    g = math.sqrt(gy)
    return CGResult(layout.unpack(x), p, g, bool(g <= eps))


def _gram(layout: Layout) -> NDArray[np.float64]:
    """``<E_a, E_a>`` of the layout's basis (1 on the diagonal of H, 2 off it and for K)."""
    E = layout.basis.reshape(layout.n, 16)
    return np.einsum('ai,ai->a', E, E)


def _start(Z0: ArrayLike | None, layout: Layout) -> NDArray[np.float64] | None:
    """Coordinates of a warm start Z0 (checked as :func:`conjugate_gradient` does)."""
    if Z0 is None:
        return None
    Z = np.asarray(Z0, dtype=np.float64)
    if Z.shape != (4, 4) or not np.all(np.isfinite(Z)):
        raise ValueError(f'Expected a finite (4, 4) initial Z0, got shape {Z.shape}.')
    return layout.pack(Z)


def jacobi(diagonal: NDArray[np.float64], layout: Layout) -> Map:
    """The Jacobi preconditioner of a map whose normal matrix in the layout's coordinates
    has this diagonal: ``Y = Σ_a <E_a, G> / N_aa E_a``, which makes CG run on the
    unit-diagonal normal matrix, the same for the bias and the inertia whose curvatures
    differ by orders of magnitude (M36)."""
    E = layout.basis.reshape(layout.n, 16)
    d = np.where(diagonal > 0, diagonal, 1.0)

    def apply(G: NDArray[np.float64]) -> NDArray[np.float64]:
        # Σ_a <E_a, G> / N_aa E_a, as two small matrix products
        return (((E @ G.reshape(16)) / d) @ E).reshape(4, 4)

    return apply


def solve(
    sums: FayetSums,
    Z0: ArrayLike | None = None,
    *,
    layout: Layout = INERTIAL,
    settings: SolverSettings = SolverSettings(),
) -> CGResult:
    """Minimise J of ``sums`` over the layout's subspace by the paper's CG (:func:`matrix_cg`
    on the normal matrix, assembled once), preconditioned by its diagonal when
    ``settings.precondition``; :func:`conjugate_gradient` on ``sums.L`` is the reference."""
    N, b = sums.normal_equations(layout)
    return matrix_cg(N, b, _start(Z0, layout), layout=layout, settings=settings)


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
    N, b = sums.normal_equations(layout)

    def cg(rhs: NDArray[np.float64], start: ArrayLike | None) -> CGResult:
        return matrix_cg(N, rhs, _start(start, layout), layout=layout, settings=settings)

    B_d = layout.project(sums.B_lag)
    r0, r1 = cg(b, Z0), cg(np.einsum('aij,ij->a', layout.basis, B_d), Z1)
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
