"""The stop-and-go simulator: exact derivatives, rests that rest, Newton–Euler = Fayet form."""

from __future__ import annotations

import numpy as np
import pytest

from fayet_ros import sim
from fayet_ros.core import fayet, rotations

GRAVITY = (0.0, 0.0, -9.81)


@pytest.fixture(scope='module')
def motion() -> sim.StopAndGo:
    return sim.stop_and_go(np.random.default_rng(7))


def _switches(m: sim.StopAndGo) -> np.ndarray:
    # instants where the acceleration jumps: start and end of each ramp of each move
    starts = m.initial_rest + np.arange(len(m.translations)) * (m.move_time + m.rest_time)
    offsets = [0.0, m.ramp_time, m.move_time - m.ramp_time, m.move_time]
    return (starts[:, None] + np.array(offsets)).ravel()


def test_derivatives_are_exact(motion):
    t = np.linspace(0.0, motion.duration, 4001)
    t = t[np.abs(t[:, None] - _switches(motion)[None]).min(axis=1) > 1e-3]  # smooth pieces
    h = 1e-5
    a, m, b = motion.sample(t - h), motion.sample(t), motion.sample(t + h)
    # central differences: O(h^2) truncation + O(eps / h^2) rounding, 1e-5 of the signal
    T_dd = (b.T - 2 * m.T + a.T) / h**2
    np.testing.assert_allclose(T_dd, m.T_dd, atol=2e-5 * np.abs(m.T_dd).max())
    W = np.swapaxes(m.R, 1, 2) @ (b.R - a.R) / (2 * h)  # R^T R_d = omega_b×
    np.testing.assert_allclose(fayet.unskew(W), m.omega_b, atol=1e-8)
    alpha = (b.omega_b - a.omega_b) / (2 * h)
    np.testing.assert_allclose(alpha, m.alpha_b, atol=1e-8)
    np.testing.assert_allclose(
        np.swapaxes(m.R, 1, 2) @ m.R, np.broadcast_to(np.eye(3), m.R.shape), atol=1e-14
    )


def test_rests_and_moves(motion):
    starts = _switches(motion)[::4]
    # at rest before the first move and between moves: no velocity, no acceleration
    rest = np.concatenate(
        [
            np.linspace(0.0, starts[0], 50),
            *[
                np.linspace(s + motion.move_time, s + motion.move_time + motion.rest_time, 50)
                for s in starts
            ],
        ]
    )
    r = motion.sample(rest)
    assert np.abs(r.omega_b).max() == 0 and np.abs(r.alpha_b).max() == 0
    assert np.abs(r.T_dd).max() == 0
    # each move ends at T_k + ΔT_k, R_k exp(φ_k×); accelerations jump by the ramp's a
    end = motion.sample(starts + motion.move_time)
    np.testing.assert_allclose(
        np.diff(np.concatenate([[motion.origin], end.T]), axis=0), motion.translations, atol=1e-14
    )
    begin = motion.sample(starts)
    turn = np.swapaxes(begin.R, 1, 2) @ end.R
    np.testing.assert_allclose(
        turn, rotations.rotation_vector_to_matrix(motion.rotations), atol=1e-14
    )
    v = 1.0 / (motion.move_time - motion.ramp_time)
    ramp = motion.sample(starts + 0.5 * motion.ramp_time)
    np.testing.assert_allclose(ramp.alpha_b, motion.rotations * v / motion.ramp_time, rtol=1e-14)


def test_world_axis_turns():
    body = sim.stop_and_go(np.random.default_rng(7))
    world = sim.stop_and_go(np.random.default_rng(7), turns='world')
    np.testing.assert_array_equal(world.translations, body.translations)  # the same draws
    starts = _switches(world)[::4]
    begin, end = world.sample(starts), world.sample(starts + world.move_time)
    for k, (R0, R1) in enumerate(zip(begin.R, end.R, strict=True)):
        # R1 R0^T = exp(angle e×): a turn of 1.5 rad about the world axis k mod 3
        turn = rotations.rotation_vector_to_matrix(np.eye(3)[k % 3] * 1.5)
        assert np.allclose(R1 @ R0.T, turn, atol=1e-14) or np.allclose(
            R1 @ R0.T, turn.T, atol=1e-14
        )
    with pytest.raises(ValueError, match='turns'):
        sim.stop_and_go(np.random.default_rng(7), turns='tool')


@pytest.mark.parametrize('frame', ['body', 'world'])
def test_newton_euler_equals_the_fayet_form(frame):
    rec = sim.stop_and_go_experiment(
        gravity=GRAVITY, wrench_frame=frame, rng=np.random.default_rng(3)
    )
    assert rec.pose_stamps.size == rec.wrench_stamps.size == 901  # 9 s at 100 Hz
    np.testing.assert_array_equal(rec.pose_stamps, rec.wrench_stamps)
    # the sample times as record() makes them (stamps would round to either side of a jump)
    m = sim.stop_and_go(np.random.default_rng(3)).sample(np.arange(901) / 100.0)
    R = rotations.quaternion_to_matrix(rec.quaternions)
    np.testing.assert_allclose(R, m.R, atol=1e-14)
    F, M = rec.forces, rec.torques
    if frame == 'world':  # back to B axes
        F, M = (
            (np.swapaxes(R, 1, 2) @ F[..., None])[..., 0],
            (np.swapaxes(R, 1, 2) @ M[..., None])[..., 0],
        )
    H = rec.truth.pseudo_inertia
    lhs = fayet.fayet_body(H, fayet.psi(m.R, m.R_dd, m.T_dd, GRAVITY))
    np.testing.assert_allclose(lhs, fayet.gamma_body(M, F), atol=1e-12)


def test_quantise():
    rec = sim.stop_and_go_experiment(gravity=GRAVITY, rng=np.random.default_rng(3))
    q = sim.quantise(rec, force_step=0.05, torque_step=0.002)
    np.testing.assert_allclose(q.forces / 0.05, np.round(q.forces / 0.05), atol=1e-9)
    np.testing.assert_allclose(q.torques / 0.002, np.round(q.torques / 0.002), atol=1e-9)
    assert np.abs(q.forces - rec.forces).max() <= 0.025 + 1e-12
    assert np.abs(q.torques - rec.torques).max() <= 0.001 + 1e-12
    assert np.abs(q.forces - rec.forces).max() > 0.02  # it did round
    with pytest.raises(ValueError, match='force_step'):
        sim.quantise(rec, force_step=0.0, torque_step=0.002)
