"""Oracles: the Fayet form against Newton–Euler dynamics written independently."""

from __future__ import annotations

import numpy as np
from support import GRAVITY, payload_body

from fayet_ros import sim
from fayet_ros.core import fayet, solvers
from fayet_ros.core.layout import WITH_BIAS, vech
from fayet_ros.core.sums import FayetSums


def _motion(t):
    return sim.SumOfSines.robot_excitation(np.random.default_rng(7)).sample(t)


def test_simulator_derivatives_are_exact():
    t = np.linspace(0.0, 10.0, 501)
    h = 1e-5
    m, mp, mm = _motion(t), _motion(t + h), _motion(t - h)
    # central differences (error ~ h^2 |x'''|) agree with the analytic derivatives
    np.testing.assert_allclose(
        m.R @ fayet.skew(m.omega_b), (mp.R - mm.R) / (2 * h), rtol=0, atol=1e-7
    )
    np.testing.assert_allclose(m.alpha_b, (mp.omega_b - mm.omega_b) / (2 * h), rtol=0, atol=1e-6)
    T_dd = (mp.T - 2 * m.T + mm.T) / h**2
    np.testing.assert_allclose(m.T_dd, T_dd, rtol=0, atol=1e-3)


def test_fayet_form_equals_newton_euler():
    body = payload_body()
    m = _motion(np.linspace(0.0, 30.0, 3001))
    force, torque = sim.inverse_dynamics(body, m, GRAVITY)
    H = body.pseudo_inertia
    # body form: Psi H - H Psi^T = Gamma_B
    A = fayet.fayet_body(H, fayet.psi(m.R, m.R_dd, m.T_dd, GRAVITY))
    np.testing.assert_allclose(A, fayet.gamma(torque, force), rtol=0, atol=1e-10)
    # world form, the paper's (2.2): Theta H Omega^T - Omega H Theta^T = Gamma_W
    Aw = fayet.fayet_world(H, fayet.omega(m.R), fayet.theta(m.R_dd, m.T_dd, GRAVITY))
    Fw = (m.R @ force[..., None])[..., 0]
    Mw = (m.R @ torque[..., None])[..., 0]
    np.testing.assert_allclose(Aw, fayet.gamma(Mw, Fw), rtol=0, atol=1e-10)
    np.testing.assert_allclose(
        fayet.gamma_body(Mw, Fw, m.R), fayet.gamma(torque, force), rtol=0, atol=1e-12
    )


def test_regressor_matches_matrix_form():
    rng = np.random.default_rng(8)
    Psi = fayet.psi(
        _motion(np.array([0.3, 1.7])).R, rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 3))
    )
    H = payload_body().pseudo_inertia
    Y = fayet.regressor(Psi)
    torque, force = fayet.wrench_from_gamma(fayet.fayet_body(H, Psi))
    np.testing.assert_allclose(Y @ vech(H), np.concatenate([torque, force], -1), atol=1e-14)
    # with the bias: the model wrench of Z = H + K is that of H plus the bias
    b_F, b_M = np.array([1.0, -2.0, 0.5]), np.array([0.1, 0.2, -0.3])
    Z = H + fayet.gamma(b_M, b_F)
    x = WITH_BIAS.pack(Z)
    np.testing.assert_allclose(x[10:], np.concatenate([b_F, b_M]), rtol=0, atol=1e-15)
    expected = np.concatenate([torque + b_M, force + b_F], -1)
    np.testing.assert_allclose(fayet.regressor(Psi, WITH_BIAS) @ x, expected, atol=1e-14)


def test_exact_samples_recover_H():
    body = payload_body()
    t = np.linspace(0.0, 20.0, 2001)
    m = _motion(t)
    force, torque = sim.inverse_dynamics(body, m, GRAVITY)
    sums = FayetSums()
    sums.add(
        fayet.psi(m.R, m.R_dd, m.T_dd, GRAVITY),
        fayet.gamma(torque, force),
        np.full(t.size, t[1] - t[0]),
    )
    result = solvers.solve(sums)
    np.testing.assert_allclose(result.H, body.pseudo_inertia, rtol=0, atol=1e-9)
    # J = 1/2 <H, L H> - <B, H> + c cancels to rounding (~1e-16 c) at the exact solution
    assert sums.J(result.H) < 1e-12 * sums.c


def test_the_body_form_of_a_stack_is_that_of_each_sample():
    # one H for a stack of Psi is one (4n, 4) x (4, 4) product: the reference is each
    # sample's own product, and a non-contiguous stack gives the same
    rng = np.random.default_rng(8)
    Psi = rng.normal(size=(300, 4, 4))
    H = rng.normal(size=(4, 4))  # not symmetric: a transposed product would show
    want = np.stack([P @ H - (P @ H).T for P in Psi])  # H^T in the second for a general H
    for stack in (Psi, Psi[::2], np.swapaxes(np.swapaxes(Psi, 1, 2).copy(), 1, 2)):
        got = fayet.fayet_body(H, stack)
        ref = want if stack.shape[0] == 300 else want[::2]
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14 * np.abs(ref).max())
    assert fayet.fayet_body(H, Psi[0]).shape == (4, 4)
    assert fayet.fayet_body(np.stack([H, 2 * H]), Psi[:2]).shape == (2, 4, 4)
