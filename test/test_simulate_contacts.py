"""The simulator's disturbances: contact episodes (a push on the body) and a payload switch
(grasp, release, tool change), in numpy and through fayet_simulate."""

from __future__ import annotations

import numpy as np
import pytest
from support import GRAVITY, NOISY, load_bag, payload_recording, run_cli

from fayet_ros import sim
from fayet_ros.cli.simulate import simulate_main
from fayet_ros.core import fayet

RATE = 1000.0  # the payload scenario's wrench rate [Hz]
OFFSET = 0.00037  # its wrench grid's offset from the pose grid [s]


def _wrench_times(rec: sim.Recording) -> np.ndarray:
    """The wrench sampling times [s from the start] exactly as ``record`` makes them."""
    return OFFSET + np.arange(rec.wrench_stamps.size) / RATE


# ---------------------------------------------------------------------- contacts
def test_contact_profile():
    c = sim.Contact(2.0, 1.0, force=(3.0, -4.0, 12.0), torque=(0.1, 0.0, -0.2))
    assert c.ramp == sim.CONTACT_RAMP == 0.1
    t = np.linspace(0.0, 5.0, 500_001)  # 10 µs steps
    s = c.profile(t)
    outside = (t < 2.0) | (t >= 3.0)
    assert np.all(s[outside] == 0.0)
    assert np.all(s[(t >= 2.1) & (t <= 2.9)] == 1.0)
    ramp = (t > 2.0) & (t < 2.1)
    assert np.all((s[ramp] > 0.0) & (s[ramp] < 1.0)) and np.all(np.diff(s[ramp]) > 0)
    # smooth: continuous (no step of more than the slope's bound π/(2 r) dt), flat at the ends
    assert np.abs(np.diff(s)).max() <= np.pi / (2 * c.ramp) * 1e-5 * (1 + 1e-9)
    np.testing.assert_allclose(c.profile([2.05, 2.95]), [0.5, 0.5], rtol=0, atol=1e-12)
    assert c.profile([2.0 + 1e-6])[0] < 1e-9 and c.profile([3.0 - 1e-6])[0] < 1e-9
    np.testing.assert_allclose(np.trapezoid(s, t), c.duration - c.ramp, rtol=0, atol=1e-9)
    # the summed wrench: the profile times the force and torque, two contacts add
    F, M = sim.contact_wrench_at([c], t[::1000])
    np.testing.assert_array_equal(F, s[::1000, None] * np.array(c.force))
    np.testing.assert_array_equal(M, s[::1000, None] * np.array(c.torque))
    F2, _ = sim.contact_wrench_at([c, c], t[::1000])
    np.testing.assert_allclose(F2, 2 * F, rtol=0, atol=1e-15)
    # a short contact ramps over a quarter of its duration
    short = sim.Contact(1.0, 0.2, force=(1.0, 0.0, 0.0))
    assert short.ramp == pytest.approx(0.05)
    np.testing.assert_allclose(np.trapezoid(short.profile(t), t), 0.15, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match='duration > 0'):
        sim.Contact(1.0, 0.0)


def test_with_contacts_adds_the_contact_wrench_and_nothing_else():
    rec = payload_recording(duration=6.0, noise=NOISY)
    contacts = (
        sim.Contact(1.0, 1.5, force=(5.0, -3.0, 8.0), torque=(0.2, 0.1, -0.3)),
        sim.Contact(3.5, 0.8, force=(0.0, 10.0, 0.0)),
    )
    out = sim.with_contacts(rec, contacts)
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) * 1e-9
    F, M = sim.contact_wrench_at(contacts, t)
    assert np.abs(F).max() > 9.9  # the contacts are there
    np.testing.assert_allclose(out.forces - rec.forces, F, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.torques - rec.torques, M, rtol=0, atol=1e-12)
    quiet = ~np.any(F != 0.0, axis=1)
    assert quiet.sum() > 0.5 * t.size
    np.testing.assert_array_equal(out.forces[quiet], rec.forces[quiet])
    for name in ('pose_stamps', 'positions', 'quaternions', 'wrench_stamps'):
        np.testing.assert_array_equal(getattr(out, name), getattr(rec, name))
    assert out.wrench_frame == rec.wrench_frame and out.truth is rec.truth and out.switch is None
    # before the sensor model: a reaction sensor reports the contact negated
    sensor = sim.Sensor(reaction=True)
    seen = sim.measured(out, sensor).forces - sim.measured(rec, sensor).forces
    np.testing.assert_allclose(seen, -F, rtol=0, atol=1e-12)


def test_pushes_are_seeded_apart_and_within_bounds():
    duration = 20.0
    p = sim.pushes(duration, np.random.default_rng(5))
    assert p == sim.pushes(duration, np.random.default_rng(5))
    assert p != sim.pushes(duration, np.random.default_rng(6))
    for n, length, low, high in ((3, 1.5, 5.0, 15.0), (6, 2.0, 1.0, 2.0), (1, 0.5, 7.0, 7.0)):
        p = sim.pushes(duration, np.random.default_rng(7), n, length, low, high)
        assert len(p) == n
        starts = np.array([c.start for c in p])
        assert np.all(np.diff(starts) >= length)  # in order and apart: [start, start + length)
        assert starts[0] >= 0.2 * duration and starts[-1] + length <= 0.9 * duration
        assert all(c.duration == length and c.torque == (0.0, 0.0, 0.0) for c in p)
        magnitudes = np.linalg.norm([c.force for c in p], axis=1)
        assert np.all((magnitudes >= low - 1e-12) & (magnitudes <= high + 1e-12))
    with pytest.raises(ValueError, match='do not fit'):
        sim.pushes(duration, np.random.default_rng(1), n=10)


def test_arm_contacts_add_to_the_payload_wrench():
    contacts = (sim.Contact(0.5, 1.0, force=(4.0, 0.0, -6.0), torque=(0.0, 0.3, 0.0)),)

    def arm(**kw: object) -> sim.ArmRecording:
        return sim.arm_experiment(duration=2.0, rng=np.random.default_rng(2), **kw)  # type: ignore[arg-type]

    plain, pushed = arm(), arm(contacts=contacts)
    F, M = sim.contact_wrench_at(contacts, (plain.wrench_stamps - plain.wrench_stamps[0]) * 1e-9)
    assert np.abs(F).max() == pytest.approx(6.0)
    np.testing.assert_allclose(pushed.forces - plain.forces, F, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pushed.torques - plain.torques, M, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- the payload switch
def _experiment(seed: int, **kw: object) -> sim.Recording:
    return sim.payload_experiment(
        duration=4.0,
        gravity=GRAVITY,
        rng=np.random.default_rng(seed),
        **kw,  # type: ignore[arg-type]
    )


@pytest.mark.parametrize('noise', [sim.Noise(), NOISY], ids=['clean', 'noisy'])
def test_switch_is_the_first_body_then_the_second(noise):
    first, second, t_s = sim.payload_body(), sim.payload_body_plus(), 1.7
    assert second.mass == pytest.approx(first.mass + 0.5)
    rec = _experiment(3, noise=noise, switch=(t_s, second))
    before = _experiment(3, noise=noise)
    after = _experiment(3, noise=noise, body=second)
    np.testing.assert_array_equal(rec.truth.pseudo_inertia, first.pseudo_inertia)
    assert rec.switch is not None and rec.switch[0] == t_s and rec.switch[1] is second
    late = _wrench_times(rec) >= t_s
    assert 0 < late.sum() < late.size
    for name in ('forces', 'torques'):
        np.testing.assert_array_equal(getattr(rec, name)[~late], getattr(before, name)[~late])
        np.testing.assert_array_equal(getattr(rec, name)[late], getattr(after, name)[late])
        assert not np.allclose(getattr(before, name)[late], getattr(after, name)[late])
    for name in ('pose_stamps', 'positions', 'quaternions', 'wrench_stamps'):
        np.testing.assert_array_equal(getattr(rec, name), getattr(before, name))
    # the switch survives the sensor model, the ADC and contacts
    assert sim.measured(rec, sim.Sensor(reaction=True)).switch == rec.switch
    assert sim.quantise(rec, force_step=0.01, torque_step=0.001).switch == rec.switch
    assert sim.with_contacts(rec, ()).switch == rec.switch


def test_switched_wrench_obeys_newton_euler_of_each_body():
    first, second, t_s = sim.payload_body(), sim.payload_body_plus(1.2), 2.0
    rec = _experiment(4, switch=(t_s, second))
    t = _wrench_times(rec)
    m = sim.SumOfSines.robot_excitation(np.random.default_rng(4)).sample(t)
    Psi = fayet.psi(m.R, m.R_dd, m.T_dd, GRAVITY)
    Gamma = fayet.gamma(rec.torques, rec.forces)
    late = t >= t_s
    for body, part in ((first, ~late), (second, late)):
        model = fayet.fayet_body(body.pseudo_inertia, Psi[part])
        np.testing.assert_allclose(model, Gamma[part], rtol=0, atol=1e-10)
    wrong = fayet.fayet_body(first.pseudo_inertia, Psi[late]) - Gamma[late]
    assert np.abs(wrong).max() > 1.0  # 1.2 kg more: the first body's model is off by newtons


def test_switch_time_must_be_inside_the_recording():
    for t_s in (0.0, 4.0, -1.0, float('nan')):
        with pytest.raises(ValueError, match='switch time'):
            _experiment(1, switch=(t_s, sim.payload_body_plus()))
    with pytest.raises(ValueError, match='extra mass'):
        sim.payload_body_plus(0.0)


# ---------------------------------------------------------------------- fayet_simulate
def test_simulate_writes_pushes_and_a_switch(tmp_path):
    pushed, switched = tmp_path / 'pushed', tmp_path / 'switched'
    proc = run_cli('fayet_simulate', str(pushed), '--pushes', '3', '--duration', '20')
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().endswith('(mcap), 3 contacts')
    assert simulate_main([str(switched), '--switch-at', '10', '--duration', '20']) == 0
    # the bags hold what the library makes of the same seed (--seed 1; pushes: its own stream)
    rec = sim.payload_experiment(duration=20.0, gravity=GRAVITY, rng=np.random.default_rng(1))
    contacts = sim.pushes(20.0, np.random.default_rng([1, 1]), 3)
    expected = sim.with_contacts(rec, contacts)
    got = load_bag(pushed)
    np.testing.assert_array_equal(got.wrench.forces, expected.forces)
    np.testing.assert_array_equal(got.wrench.torques, expected.torques)
    assert np.abs(got.wrench.forces - rec.forces).max() > 4.0
    expected = sim.payload_experiment(
        duration=20.0,
        gravity=GRAVITY,
        rng=np.random.default_rng(1),
        switch=(10.0, sim.payload_body_plus()),
    )
    got = load_bag(switched)
    np.testing.assert_array_equal(got.wrench.forces, expected.forces)
    np.testing.assert_array_equal(got.pose.positions, rec.positions)
    assert got.truth.mass == pytest.approx(sim.payload_body().mass)


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--contact', '1', '0', '1', '1', '1'], 'duration must be > 0'),
        (['--contact', '25', '1', '1', '1', '1'], 'start must be in'),
        (['--contact', '1', '1', '1', '1', '1', '--pushes', '2'], 'not both'),
        (['--pushes', '0'], '--pushes must be >= 1'),
        (['--pushes', '40'], 'do not fit'),
        (['--switch-at', '0'], '--switch-at must be in'),
        (['--switch-at', '20'], '--switch-at must be in'),
        (['--switch-mass', '1'], 'goes with --switch-at'),
        (['--switch-at', '5', '--switch-mass', '-1'], '--switch-mass must be > 0'),
        (['--scenario', 'paper', '--pushes', '2'], 'do not apply to --scenario paper'),
        (['--scenario', 'arm', '--switch-at', '3'], 'options of --scenario payload'),
    ],
)
def test_simulate_refuses_bad_disturbances(tmp_path, capsys, args, message):
    out = tmp_path / 'x'
    assert simulate_main([str(out), '--duration', '20', *args]) == 2  # a usage error
    err = capsys.readouterr().err
    assert err.startswith('error: ') and message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_simulate_bad_switch_as_a_user_runs_it(tmp_path):
    proc = run_cli('fayet_simulate', str(tmp_path / 'x'), '--duration', '20', '--switch-at', '30')
    assert proc.returncode == 2 and proc.stderr.startswith('error: --switch-at must be in')
    assert len(proc.stderr.strip().splitlines()) == 1
