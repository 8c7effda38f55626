"""fayet_excite's ROS-free parts: the body's motion along a chain (against the arm's own
Denavit–Hartenberg recursion and finite differences), the Fourier series and its bounds,
the information (sums against the regressor, the gradient against finite differences), the
limits at every instant of a designed and of a static motion, the files, the markers' shapes,
and the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support import run_cli
import yaml

from fayet_ros import sim
from fayet_ros.core.inertia import InertialParameters, box
from fayet_ros.core.layout import WITH_BIAS
from fayet_ros.core.rotations import quaternion_to_matrix, rotation_vector_to_matrix
from fayet_ros.excite import design as de
from fayet_ros.excite import trajectory
from fayet_ros.excite.fourier import FourierMotion, RestToRest
from fayet_ros.excite.information import (
    CRITERIA,
    GRAVITY,
    DesignError,
    Regressor,
    WrenchNoise,
    information,
    payload_guess,
)
from fayet_ros.excite.limits import Limits, check_limits
from fayet_ros.excite.motion import body_motion, position_jacobian
from fayet_ros.excite.static import static_motion, static_poses
from fayet_ros.report import markers
from fayet_ros.robot.urdf import parse_urdf
from fayet_ros.sim.dynamics import inverse_dynamics

ARM = parse_urdf(sim.urdf_text())
START = np.array([0.0, -1.7, 1.6, -1.5, -1.4, 0.0])  # the bundled recording's q0


@pytest.fixture(scope='module')
def chain():
    return ARM.chain('world', sim.SENSOR)


def _baseline_limits(chain) -> Limits:
    """The bundled recording's motion: its range, peak speeds and accelerations, lowest
    height (sampled at 2 kHz over its 10 s period)."""
    tr = sim.FourierTrajectory.random(np.random.default_rng(1))
    t = np.linspace(0.0, 10.0, 20001)
    q, qd, qdd = tr.sample(t)
    z = chain.transforms(q)[:, 2, 3]
    return Limits(q.min(0), q.max(0), np.abs(qd).max(0), np.abs(qdd).max(0), float(z.min()))


def _jerks(tr: sim.FourierTrajectory, t: np.ndarray) -> np.ndarray:
    lw = 2 * np.pi * tr.f_base * np.arange(1, tr.a.shape[1] + 1)
    s, c = np.sin(t[:, None] * lw), np.cos(t[:, None] * lw)
    return -c @ (tr.a * lw**2).T - s @ (tr.b * lw**2).T


# ---------------------------------------------------------------------------- kinematics
def test_body_motion_equals_the_arms_dh_recursion(chain):
    tr = sim.FourierTrajectory.random(np.random.default_rng(3))
    t = np.linspace(0.0, 10.0, 401)
    q, qd, qdd = tr.sample(t)
    m = body_motion(chain, q, qd, qdd)
    ref = sim.sensor_motion(t, q, qd, qdd)
    np.testing.assert_allclose(m.R, ref.R, atol=1e-12)
    np.testing.assert_allclose(m.T, ref.T, atol=1e-12)
    np.testing.assert_allclose(m.acceleration, ref.T_dd, atol=1e-11)
    np.testing.assert_allclose(m.omega, ref.omega_b, atol=1e-12)
    np.testing.assert_allclose(m.alpha, ref.alpha_b, atol=1e-11)
    # the Jacobian gives ω and Ṫ from the joint speeds; position_jacobian the same Ṫ part
    T, J = position_jacobian(chain, q)
    np.testing.assert_allclose(T, m.T, atol=1e-14)
    np.testing.assert_allclose(J, m.jacobian[:, 3:], atol=1e-14)
    np.testing.assert_allclose(np.einsum('nij,nj->ni', m.jacobian[:, 3:], qd), m.velocity,
                               atol=1e-12)  # fmt: skip


@pytest.mark.parametrize('base, tip', [('world', 'ft_sensor'), ('wrist_3_link', 'upper_arm_link')])
def test_body_motion_and_jerk_against_finite_differences(base, tip):
    # the second chain runs up from W to the common ancestor, then down (every joint inverted)
    ch = ARM.chain(base, tip)
    k = len(ch.actuated)
    rng = np.random.default_rng(0)
    Q, QD, QDD, Q3 = (rng.normal(size=(6, k)) for _ in range(4))

    def at(tau: float):
        return body_motion(
            ch,
            Q + tau * QD + tau**2 / 2 * QDD + tau**3 / 6 * Q3,
            QD + tau * QDD + tau**2 / 2 * Q3,
            QDD + tau * Q3,
        )  # fmt: skip

    h = 1e-5
    m0, mp, mm = body_motion(ch, Q, QD, QDD, Q3), at(h), at(-h)
    X = ch.transforms(Q)
    np.testing.assert_allclose(m0.T, X[:, :3, 3], atol=1e-14)
    np.testing.assert_allclose((mp.T - mm.T) / (2 * h), m0.velocity, atol=1e-8)
    np.testing.assert_allclose((mp.velocity - mm.velocity) / (2 * h), m0.acceleration, atol=1e-7)
    np.testing.assert_allclose((mp.acceleration - mm.acceleration) / (2 * h), m0.jerk, atol=1e-7)
    np.testing.assert_allclose((mp.alpha - mm.alpha) / (2 * h), m0.alpha_dot, atol=1e-7)
    Rdot = (mp.R - mm.R) / (2 * h)
    W = np.swapaxes(m0.R, 1, 2) @ Rdot  # ω_B×
    np.testing.assert_allclose(np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1), m0.omega,
                               atol=1e-8)  # fmt: skip


# ---------------------------------------------------------------------------- Fourier
def test_fourier_motion_rests_at_both_ends_and_keeps_its_bounds():
    rest = RestToRest(np.arange(3.0, 19.0))
    rng = np.random.default_rng(7)
    start = rng.normal(size=4)
    m = rest.motion(start, rng.normal(size=(4, rest.size)), 30.0)
    q, qd, qdd, q3 = m.sample(np.array([0.0, 30.0]), 3)
    np.testing.assert_allclose(q, [start, start], atol=1e-12)
    np.testing.assert_allclose(qd, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd, 0.0, atol=1e-12)
    # the analytic bounds hold at every one of 300 000 instants (and are not absurdly loose)
    t = np.linspace(0.0, 30.0, 300001)
    q, qd, qdd, q3 = m.sample(t, 3)
    b = m.bounds()
    for sampled, bound in ((np.abs(q - start), b.position), (np.abs(qd), b.velocity),
                           (np.abs(qdd), b.acceleration), (np.abs(q3), b.jerk)):  # fmt: skip
        peak = sampled.max(axis=0)
        assert np.all(peak <= bound), (peak, bound)
        assert np.all(peak > 0.2 * bound)
    # derivatives are derivatives
    h = 1e-4
    qp, qm = m.sample(t[1000:1010] + h, 0)[0], m.sample(t[1000:1010] - h, 0)[0]
    np.testing.assert_allclose((qp - qm) / (2 * h), qd[1000:1010], rtol=1e-6, atol=1e-8)


def test_fourier_motion_rejects_bad_coefficients():
    with pytest.raises(ValueError, match='harmonic numbers'):
        FourierMotion(np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), 10.0, np.array([1, 2]))
    with pytest.raises(ValueError, match='duration'):
        FourierMotion(np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), 0.0)


# ---------------------------------------------------------------------------- information
def test_information_from_the_estimators_sums_equals_the_regressors(chain):
    tr = sim.FourierTrajectory.random(np.random.default_rng(1))
    t = np.arange(0.0, 10.0, 0.02)
    q, qd, qdd = tr.sample(t)
    y = (q, qd, qdd, _jerks(tr, t))
    w = np.full(t.size, 0.02)
    body, noise = sim.arm_payload(), WrenchNoise(0.3, 0.02, 500.0)
    info = information(chain, y, w, body, noise)
    G = Regressor(chain, body)(*y)
    direct = np.einsum('m,mra,r,mrb->ab', w, G, noise.weights, G)
    np.testing.assert_allclose(info, direct, rtol=1e-12, atol=1e-12 * np.abs(info).max())
    # the model wrench of the regressor is the simulator's Newton-Euler wrench (M12)
    ref = sim.sensor_motion(t, q, qd, qdd)
    force, torque = inverse_dynamics(body, ref, (0.0, 0.0, -9.81))
    x = np.concatenate([WITH_BIAS.pack(body.pseudo_inertia), [0.0]])  # no offset, no lag
    wrench = G @ x
    np.testing.assert_allclose(wrench[:, :3], torque, atol=1e-10)
    np.testing.assert_allclose(wrench[:, 3:], force, atol=1e-10)


@pytest.mark.parametrize('criterion', CRITERIA)
def test_the_criterions_gradient_is_its_derivative(chain, criterion):
    limits = _baseline_limits(chain)
    settings = de.DesignSettings(duration=10.0, criterion=criterion)
    guess = payload_guess(1.2, (0, 0, 0.05))
    p = de._Problem(chain, START, limits, settings, WrenchNoise(), guess, np.array(GRAVITY))
    z = de._first_guess(p, 1, 1)
    value, grad = p.objective(z)
    assert value == pytest.approx(p.objective(z, gradient=False)[0], rel=1e-12)
    d = np.random.default_rng(2).normal(size=z.size)
    h = 1e-6
    fd = (p.objective(z + h * d, False)[0] - p.objective(z - h * d, False)[0]) / (2 * h)
    assert grad @ d == pytest.approx(fd, rel=1e-4)
    # and the constraints' Jacobian
    c, J = p.constraints(z)
    fdc = (p._constraints(z + h * d)[0] - p._constraints(z - h * d)[0]) / (2 * h)
    np.testing.assert_allclose(J @ d, fdc, rtol=1e-4, atol=1e-6)


# ---------------------------------------------------------------------------- limits
@pytest.fixture(scope='module')
def short_design(chain):
    """A 12 s design under the bundled recording's limits."""
    limits = _baseline_limits(chain)
    return limits, de.design_motion(
        chain, START, limits, settings=de.DesignSettings(duration=12.0)
    )


def test_a_designed_motion_holds_every_limit_at_every_instant(chain, short_design):
    limits, d = short_design
    m = d.motion
    assert d.check.ok, d.check.violations
    # independently of check_limits: 20 kHz samples, and the analytic bounds of the series
    t = np.linspace(0.0, m.duration, int(m.duration * 20000) + 1)
    q, qd, qdd = m.sample(t, 2)
    assert np.all(q >= limits.lower - 1e-12) and np.all(q <= limits.upper + 1e-12)
    assert np.all(np.abs(qd).max(0) <= limits.velocity)
    assert np.all(np.abs(qdd).max(0) <= limits.acceleration)
    z = chain.transforms(q[::20])[:, 2, 3]
    assert z.min() >= limits.min_height
    b = m.bounds()
    assert np.all(b.velocity < 3 * limits.velocity)  # bounded, if loosely
    # the limits are used, not avoided: each joint reaches one of them
    use = np.max(np.stack([
        np.abs(qd).max(0) / limits.velocity, np.abs(qdd).max(0) / limits.acceleration,
        (q.max(0) - START) / np.maximum(limits.upper - START, 1e-9),
        (START - q.min(0)) / np.maximum(START - limits.lower, 1e-9),
    ]), axis=0)  # fmt: skip
    assert np.all(use > 0.97), use
    # at rest at the start, at both ends
    q0, qd0, qdd0 = m.sample(np.array([0.0, m.duration]), 2)
    np.testing.assert_allclose(q0, [START, START], atol=1e-12)
    np.testing.assert_allclose(qd0, 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd0, 0.0, atol=1e-12)
    # and it predicts better inertia than the README's example under the same limits
    guess = payload_guess(1.0, (0, 0, 0))
    example_motion = de.example_motion(START, limits)
    example = de.prediction_of(chain, example_motion, guess, WrenchNoise(), duration=12.0)
    assert d.prediction.inertia_rms < example.inertia_rms


def test_the_check_sees_what_happens_between_samples(chain):
    # one joint: qd = cos(π t) - cos(2π t), speed peaks of 2 rad/s at t = 1, 3, ... s, which
    # samples every 10/45 s straddle
    ells = np.array([5.0, 10.0])
    a = np.zeros((6, 2))
    b = np.zeros((6, 2))
    a[5] = [1.0, -1.0]  # qd(0) = 0: at rest
    m = FourierMotion(START, a, b, 10.0, ells)
    t = np.linspace(0.0, 10.0, 100001)
    peak = np.abs(m.sample(t, 1)[1][:, 5]).max()
    coarse = np.abs(m.sample(np.linspace(0.0, 10.0, 46), 1)[1][:, 5]).max()
    limit = 0.5 * (peak + coarse)  # broken between samples only
    assert coarse < limit < peak
    lim = Limits(START - 3, START + 3, np.array([5, 5, 5, 5, 5, limit]), np.full(6, 50.0))
    bounds = m.bounds()
    check = check_limits(chain, m, lim, rate=4.5, derivative_bounds=(bounds.jerk, bounds.snap))
    assert not check.ok and 'wrist_3_joint: speed' in check.violations[0]
    wider = Limits(lim.lower, lim.upper, np.full(6, 1.01 * peak), lim.acceleration)
    fine = check_limits(chain, m, wider, derivative_bounds=(bounds.jerk, bounds.snap))
    assert fine.ok, fine.violations


def test_a_start_outside_the_limits_or_below_the_height_is_refused(chain):
    limits = _baseline_limits(chain)
    with pytest.raises(DesignError, match='outside the position limits of shoulder_pan_joint'):
        de.design_motion(chain, START + [1.0, 0, 0, 0, 0, 0], limits)
    low = Limits(limits.lower, limits.upper, limits.velocity, limits.acceleration, 5.0)
    with pytest.raises(DesignError, match='below --min-height 5.0 m'):
        de.design_motion(chain, START, low)


# ---------------------------------------------------------------------------- static poses
def test_static_poses_spread_gravity_and_move_inside_the_limits(chain):
    limits = Limits(START - 1.0, START + 1.0, np.full(6, 1.0), np.full(6, 2.0), 0.9)
    poses = static_poses(chain, START, limits, 8)
    assert poses.shape == (8, 6)
    R = chain.transforms(poses)[:, :3, :3]
    g = -np.einsum('nji,j->ni', R, [0.0, 0.0, -1.0])  # "up" seen from the sensor
    # spread: no two within 20 degrees, and the mean direction far from unit length
    cos = g @ g.T
    np.fill_diagonal(cos, -1.0)
    assert cos.max() < np.cos(np.radians(20.0))
    assert np.linalg.norm(g.mean(axis=0)) < 0.6
    m = static_motion(chain, START, poses, limits, dwell=2.0)
    check = check_limits(chain, m, limits, derivative_bounds=m.derivative_bounds())
    assert check.ok, check.violations
    # at rest during each dwell, at the start at both ends
    begins = np.concatenate([[0.0], np.cumsum(m.moves + m.dwells)[:-1]])
    for i in range(len(m.moves)):
        if m.dwells[i] > 0:
            t = begins[i] + m.moves[i] + np.linspace(0.0, m.dwells[i], 7)
            q, qd, qdd = m.sample(t, 2)
            np.testing.assert_allclose(q, np.broadcast_to(m.poses[i + 1], q.shape), atol=1e-12)
            assert np.abs(qd).max() < 1e-12 and np.abs(qdd).max() < 1e-12
    q, qd, qdd = m.sample(np.array([0.0, m.duration]), 2)
    np.testing.assert_allclose(q, [START, START], atol=1e-12)
    # mass, COM and offset identified (the moves between the poses, at the limits, tell
    # something of the inertia too)
    pred = de.prediction_of(chain, m, payload_guess(1.0, (0, 0, 0.05)), WrenchNoise())
    assert pred.mass < 0.005 and pred.com_rms < 0.002
    assert np.all(pred.bias_force < 0.05) and np.all(pred.bias_torque < 0.005)


# ---------------------------------------------------------------------------- files
def test_csv_and_yaml_files_round_trip(tmp_path, chain, short_design):
    limits, d = short_design
    s = trajectory.sample(d.motion, chain.actuated, 50.0)
    trajectory.write(s, str(tmp_path / 'm.csv'))
    trajectory.write(s, str(tmp_path / 'm.yaml'))
    t, names, q = trajectory.read_csv(str(tmp_path / 'm.csv'))
    assert names == chain.actuated
    np.testing.assert_allclose(t, np.arange(601) / 50.0, atol=1e-9)
    np.testing.assert_allclose(q, s.positions, atol=1e-10)
    header = (tmp_path / 'm.csv').read_text().splitlines()[0]
    assert header == 't,' + ','.join(sim.JOINT_NAMES)
    doc = yaml.safe_load((tmp_path / 'm.yaml').read_text())
    assert doc['joint_names'] == list(chain.actuated)
    assert len(doc['points']) == 601
    last = doc['points'][-1]
    assert last['time_from_start'] == {'sec': 12, 'nanosec': 0}
    assert doc['points'][300]['time_from_start'] == {'sec': 6, 'nanosec': 0}
    np.testing.assert_allclose(
        [p['positions'] for p in doc['points']], s.positions, rtol=0, atol=0
    )
    np.testing.assert_allclose([p['velocities'] for p in doc['points']], s.velocities, atol=0)
    np.testing.assert_allclose(
        [p['accelerations'] for p in doc['points']], s.accelerations, atol=0
    )
    for p in (doc['points'][0], last):
        assert p['velocities'] == [0.0] * 6 and p['accelerations'] == [0.0] * 6
    with pytest.raises(trajectory.TrajectoryError, match='FILE.csv or FILE.yaml'):
        trajectory.write(s, str(tmp_path / 'm.txt'))


@pytest.mark.parametrize(
    'text, words',
    [
        ('x,a\n0,1\n', 'header "t,<joint>'),
        ('t,a\n0,1\n0.1,2\n0.2,x\n0.3,4\n', 'numbers in every row'),
        ('t,a\n0,1\n0.1,2\n0.3,3\n0.4,4\n', 'uniformly'),
        ('t,a\n0,1\n0.1,2\n', 'at least 4 rows'),
    ],
)
def test_a_bad_csv_says_what_is_wrong(tmp_path, text, words):
    path = tmp_path / 'bad.csv'
    path.write_text(text)
    with pytest.raises(trajectory.TrajectoryError, match=words.replace('(', r'\(')):
        trajectory.read_csv(str(path))


# ---------------------------------------------------------------------------- markers
def test_the_box_marker_has_the_estimates_mass_and_moments():
    R = rotation_vector_to_matrix([0.3, -0.5, 0.9])
    body = box(2.0, [0.3, 0.1, 0.05], center=[0.01, -0.02, 0.1], rotation=R)
    cov = np.diag([4e-6, 1e-6, 0.25e-6])
    shapes = markers.shapes(body, com_covariance=R @ cov @ R.T,
                            identified={'mass': True, 'com': True, 'inertia': False})  # fmt: skip
    assert [(s.ns, s.id) for s in shapes] == [('com', 0), ('inertia_box', 0), ('com_2sigma', 0)]
    com, cube, ell = shapes
    assert com.kind == 'sphere' and cube.kind == 'cube' and ell.kind == 'sphere'
    np.testing.assert_allclose(com.position, body.com)
    np.testing.assert_allclose(cube.position, body.com)
    # the cube's edges along its axes are the box's: the same mass gives the same moments
    Rq = quaternion_to_matrix(cube.orientation)
    again = box(2.0, cube.scale, center=body.com, rotation=Rq)
    np.testing.assert_allclose(again.inertia, body.inertia, atol=1e-12)
    np.testing.assert_allclose(np.sort(cube.scale), [0.05, 0.1, 0.3], atol=1e-12)
    # the ellipsoid: diameters 4 sigma along the covariance's axes
    np.testing.assert_allclose(np.sort(ell.scale), 4 * np.sqrt([0.25e-6, 1e-6, 4e-6]), rtol=1e-9)
    Re = quaternion_to_matrix(ell.orientation)
    np.testing.assert_allclose(
        Re @ np.diag((ell.scale / 4) ** 2) @ Re.T, R @ cov @ R.T, atol=1e-15
    )
    assert cube.color[:3] == markers.NOT_IDENTIFIED and com.color[:3] == markers.IDENTIFIED


def test_markers_of_moments_no_box_has_and_of_no_estimate():
    # a thin rod's moments, then moments that break the triangle inequality
    edges, ok = markers.box_edges(1.0, [0.0, 0.01, 0.01])
    assert ok and edges[0] == pytest.approx(np.sqrt(0.12)) and edges[1] == 0.0
    edges, ok = markers.box_edges(1.0, [0.001, 0.002, 0.004])
    assert not ok and edges[2] == 0.0 and edges[0] > 0
    bad = InertialParameters(1.0, [0, 0, 0], np.diag([0.001, 0.002, 0.004]))
    cube = markers.shapes(bad)[1]
    assert cube.visible and cube.scale.min() == markers.MIN_EDGE
    hidden = markers.shapes(None)
    assert [s.visible for s in hidden] == [False] * 3
    assert [(s.ns, s.id) for s in hidden] == [('com', 0), ('inertia_box', 0), ('com_2sigma', 0)]
    assert not markers.shapes(bad)[2].visible  # no covariance yet: no ellipsoid


# ---------------------------------------------------------------------------- command line
@pytest.fixture(scope='module')
def urdf_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp('excite') / 'arm.urdf'
    path.write_text(sim.urdf_text())
    return path


def test_list_joints(urdf_file):
    out = run_cli('fayet_excite', '--urdf', str(urdf_file), '--body-frame', 'ft_sensor',
                  '--list-joints')  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert [ln.split('. ')[1].split(' ')[0] for ln in lines[1:]] == list(sim.JOINT_NAMES)
    assert 'position -6.28319 .. 6.28319, velocity 3.14' in lines[1]


@pytest.mark.parametrize(
    'args, words',
    [
        (['--start', '0', '0'], '--start: expected 6 positions'),
        (['--start', *map(str, START), '--max-velocity', '1', '2'], '--max-velocity: expected 6'),
        (['--start', *map(str, START), '--publish', '/x'], 'add --yes'),
        (['--start', *map(str, START), '--range', '-1'], '--range: expected values > 0'),
        (['--start', *map(str, START), '--min-height', '3'], 'below --min-height 3.0 m'),
        (
            ['--start', *map(str, START), '--out', 'x.txt', '--duration', '2'],
            'FILE.csv or FILE.yaml',
        ),
        (['--start', *map(str, START), '--static', '2'], '--static N >= 3'),
    ],
)
def test_bad_input_is_one_error_line(urdf_file, args, words):
    out = run_cli('fayet_excite', '--urdf', str(urdf_file), '--body-frame', 'ft_sensor', *args)
    assert out.returncode == 1
    assert out.stderr.startswith('error: ') and out.stderr.count('\n') == 1, out.stderr
    assert words in out.stderr


def test_the_robot_description_of_a_recording_and_a_wrong_frame(tmp_path):
    bag = str(Path(__file__).resolve().parents[1] / 'bags' / 'arm_noisy')
    out = run_cli('fayet_excite', '--robot-description', bag, '--body-frame', 'ft_sensor',
                  '--list-joints')  # fmt: skip
    assert out.returncode == 0 and 'wrist_3_joint' in out.stdout, out.stderr
    out = run_cli('fayet_excite', '--robot-description', bag, '--body-frame', 'nowhere',
                  '--list-joints')  # fmt: skip
    assert out.returncode == 1 and "body frame 'nowhere' is not a link" in out.stderr


def test_static_poses_from_the_command_line(urdf_file, tmp_path):
    out = run_cli(
        'fayet_excite', '--urdf', str(urdf_file), '--body-frame', 'ft_sensor',
        '--start', *map(str, START), '--static', '6', '--dwell', '2', '--min-height', '0.9',
        '--out', str(tmp_path / 's.csv'), '--json',
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout)
    assert r['design'] == {'kind': 'static', 'poses': 6, 'dwell': 2.0}
    assert r['limits_hold'] and r['lowest_height'] >= 0.9
    assert r['identified']['mass'] and r['identified']['com']
    t, names, q = trajectory.read_csv(str(tmp_path / 's.csv'))
    assert t[-1] == pytest.approx(r['duration']) and names == sim.JOINT_NAMES
    np.testing.assert_allclose(q[[0, -1]], [START, START], atol=1e-12)
