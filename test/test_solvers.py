"""The paper's CG on the small dense normal matrix against the 4x4 reference form, and the
barrier's feasible step length against bisection on Cholesky."""

from __future__ import annotations

import numpy as np
import pytest
from support import payload_recording, preprocess, sums_of

from fayet_ros.core.barrier import NO_TERMS, Terms, _Barrier
from fayet_ros.core.layout import INERTIAL, WITH_BIAS, Layout
from fayet_ros.core.solvers import (
    SolverSettings,
    conjugate_gradient,
    jacobi,
    matrix_cg,
    solve,
)
from fayet_ros.core.sums import FayetSums


def _random_sums(rng: np.random.Generator, n: int = 50) -> FayetSums:
    """Sums of random kinematics and wrenches: a random SPD sum of rank-one terms."""
    Psi = rng.normal(size=(n, 4, 4))
    Psi[:, 3, :] = 0.0  # the last row of Psi is zero in every Fayet form
    sums = FayetSums()
    sums.add(Psi, rng.normal(size=(n, 4, 4)), rng.uniform(0.5, 1.5, n))
    return sums


def _reference(sums: FayetSums, Z0, layout: Layout, settings: SolverSettings):  # noqa: ANN001, ANN202
    N = sums.normal_equations(layout)[0]
    M = jacobi(np.diag(N), layout) if settings.precondition else None
    return conjugate_gradient(sums.L, sums.B, Z0, layout=layout, settings=settings, precondition=M)


def _relative(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.linalg.norm(A - B) / np.linalg.norm(B))


@pytest.mark.parametrize('layout', [INERTIAL, WITH_BIAS])
@pytest.mark.parametrize('precondition', [True, False])
def test_matrix_cg_takes_the_steps_of_the_4x4_form_on_random_sums(
    layout: Layout, precondition: bool
) -> None:
    rng = np.random.default_rng(19)
    for _ in range(5):
        sums = _random_sums(rng)
        Z0 = layout.project(rng.normal(size=(4, 4)))
        for steps in (1, 3, layout.n):  # the same iterate after every step, not only at the end
            settings = SolverSettings(rtol=1e-30, max_iterations=steps, precondition=precondition)
            ref = _reference(sums, Z0, layout, settings)
            new = solve(sums, Z0, layout=layout, settings=settings)
            assert new.iterations == ref.iterations == steps
            assert _relative(new.Z, ref.Z) <= 1e-12
            assert new.gradient_norm == pytest.approx(ref.gradient_norm, rel=1e-9)


@pytest.mark.parametrize('layout', [INERTIAL, WITH_BIAS])
def test_matrix_cg_agrees_with_the_4x4_form_on_a_recording(layout: Layout) -> None:
    sums = sums_of(preprocess(payload_recording(duration=10.0)))
    for s in (1.0, 0.05):  # the paper's J and a force weighting like the estimator's
        sw = sums if s == 1.0 else sums.weighted(s)
        settings = SolverSettings()
        ref = _reference(sw, None, layout, settings)
        new = solve(sw, None, layout=layout, settings=settings)
        assert new.iterations == ref.iterations
        assert new.converged and ref.converged
        # in the energy norm of J (what CG minimises): rounding alone, whatever the
        # conditioning; entrywise at s = 1 (a condition number ~1e4)
        N = sw.normal_equations(layout)[0]
        dx, x = layout.pack(new.Z - ref.Z), layout.pack(ref.Z)
        assert np.sqrt(dx @ N @ dx / (x @ N @ x)) <= 1e-12
        if s == 1.0:
            assert _relative(new.Z, ref.Z) <= 1e-12


def test_matrix_cg_rejects_wrong_shapes() -> None:
    with pytest.raises(ValueError, match='Expected N'):
        matrix_cg(np.eye(9), np.zeros(9), layout=INERTIAL)
    with pytest.raises(ValueError, match='initial x0'):
        matrix_cg(np.eye(10), np.zeros(10), np.zeros(3), layout=INERTIAL)


def _edge_by_bisection(feasible, hi: float = 1e6) -> float:  # noqa: ANN001
    """The largest feasible t along a ray, by bisection (the oracle of the step limit)."""
    if feasible(hi):
        return np.inf
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def test_step_limit_is_the_edge_of_the_cone_and_of_the_bounds() -> None:
    rng = np.random.default_rng(7)
    sums = _random_sums(rng)
    for bounded in (False, True):
        Q = np.zeros((0, 4, 4))
        if bounded:
            A = rng.normal(size=(3, 4, 4))
            Q = 0.5 * (A + np.swapaxes(A, 1, 2))
        for _ in range(10):
            C = rng.normal(size=(4, 4))
            H = C @ C.T + 0.1 * np.eye(4)
            if bounded:  # make H strictly inside every tr(Q_k H) >= 0
                Q = Q * np.sign(np.einsum('kij,ij->k', Q, H))[:, None, None]
            terms = Terms(Q) if bounded else NO_TERMS
            barrier = _Barrier(sums, INERTIAL, SolverSettings(), terms)
            D = rng.normal(size=(4, 4))
            D = 0.5 * (D + D.T)
            limit = barrier.step_limit(H, D)
            edge = _edge_by_bisection(lambda t: terms.feasible(H + t * D))  # noqa: B023
            if np.isinf(edge):
                assert np.isinf(limit)
            else:
                assert limit == pytest.approx(edge, rel=1e-9)


@pytest.mark.parametrize('layout', [INERTIAL, WITH_BIAS])
def test_barrier_newton_step_solves_the_4x4_newton_equation(layout: Layout) -> None:
    # the step from the small dense matrix against (M42) in the 4x4 form, with every term:
    # L(D) + (w + mu) H^-1 sym(D) H^-1 + mu Σ Q_k tr(Q_k D) / t_k^2 = -grad F, on the subspace
    rng = np.random.default_rng(11)
    sums = _random_sums(rng)
    A = rng.normal(size=(3, 4, 4))
    C = rng.normal(size=(4, 4))
    H = C @ C.T + 0.1 * np.eye(4)
    Q = 0.5 * (A + np.swapaxes(A, 1, 2))
    Q = Q * np.sign(np.einsum('kij,ij->k', Q, H))[:, None, None]
    C0 = rng.normal(size=(4, 4))
    H0 = C0 @ C0.T + np.eye(4)
    w, mu = 0.3 * sums.c, 1e-2 * sums.c
    K = rng.normal(size=(4, 4))
    Z = layout.project(H + (0.1 * (K - K.T) if layout.bias else 0.0))  # sym(Z) = H
    barrier = _Barrier(sums, layout, SolverSettings(), Terms(Q, None, H0, w))
    step = barrier.newton_step(layout.pack(Z), mu)
    assert step is not None
    D = layout.unpack(step[0])
    Hi = np.linalg.inv(H)
    t = np.einsum('kij,ij->k', Q, H)
    q = np.einsum('kij,ij->k', Q, 0.5 * (D + D.T))
    grad = sums.gradient(Z, layout) + w * np.linalg.inv(H0) - (w + mu) * Hi
    grad = grad - mu * np.tensordot(1.0 / t, Q, axes=1)
    lhs = sums.L(D) + (w + mu) * Hi @ (0.5 * (D + D.T)) @ Hi + mu * np.tensordot(q / t**2, Q, 1)
    residual = layout.project(lhs + grad)
    assert np.linalg.norm(residual) <= 1e-10 * np.linalg.norm(layout.project(grad))
    # the decrement is <-grad F, D>
    assert step[1] == pytest.approx(-float(np.sum(layout.project(grad) * D)), rel=1e-9)
