"""Never confidently wrong: the fit check names what a user got wrong (issue: the table of
misuses), and says nothing on good recordings."""

from __future__ import annotations

from dataclasses import replace
import json

import numpy as np
import pytest
from support import BAGS, GRAVITY, NOISY, errors, payload_recording, run_cli

from fayet_ros import sim
from fayet_ros.pipeline.offline import OFFLINE
from fayet_ros.pipeline.recordings import write_recording

UNZEROED = sim.Sensor(bias_force=(3.0, 0.0, 0.0), bias_torque=(0.1, 0.0, 0.0))


def _bag(tmp_path, rec, name='bag'):
    path = str(tmp_path / name)
    write_recording(rec, path)
    return path


#: fayet_identify's exit statuses: an estimate that fits with mass and COM identified, and
#: one printed whose fit fails or whose mass or COM is not identified
TRUSTED, NOT_TRUSTED = 0, 3


def _identify(path, *args, status=TRUSTED):
    out = run_cli('fayet_identify', path, '--json', *args)
    assert out.returncode == status, out.stderr
    return json.loads(out.stdout), out.stderr


def _turned(rec, R):
    return replace(rec, forces=rec.forces @ R.T, torques=rec.torques @ R.T)


@pytest.fixture(scope='module')
def noisy(tmp_path_factory):
    """20 s of the payload, noisy (the bundled bags' scenario)."""
    return payload_recording(seed=11, duration=20.0, noise=NOISY)


GOOD = [
    ('payload_clean', ()),
    ('payload_noisy', ()),
    ('payload_damaged', ()),
    ('payload_world_noisy', ('--wrench-frame', 'world')),
    ('paper_1N', ('--cutoff', '0')),
    ('paper_5N', ('--cutoff', '0')),
    ('arm_noisy', ('--joint-states', '/joint_states')),
]


@pytest.mark.parametrize(('name', 'options'), GOOD, ids=[g[0] for g in GOOD])
def test_no_false_alarm_on_the_bundled_bags(name, options):
    # the paper's 1 s recordings fit, but are too short for an uncertainty: nothing is
    # identified, and the exit status says so
    status = NOT_TRUSTED if name.startswith('paper') else TRUSTED
    out, stderr = _identify(str(BAGS / name), *options, status=status)
    fit = out['fit']
    assert fit['ok'] and fit['warnings'] == [], fit
    assert fit['residual_ratio'] < 1.5, fit
    assert 'warning: the fit' not in stderr
    if status == TRUSTED:
        assert all(out['excitation']['identified'].values())
    else:
        assert not any(out['excitation']['identified'].values())


@pytest.mark.parametrize('duration', [10.0, 60.0])
def test_no_false_alarm_on_short_and_long_noisy_recordings(tmp_path, duration):
    rec = sim.measured(payload_recording(seed=5, duration=duration, noise=NOISY), UNZEROED)
    out, _ = _identify(_bag(tmp_path, rec))
    assert out['fit']['ok'] and out['fit']['warnings'] == [], out['fit']
    assert 0.5 < out['fit']['residual_ratio'] < 1.5


def _misfit(out, cause):
    fit = out['fit']
    assert not fit['ok'], fit
    if cause != 'cutoff':  # noise in the regressor: the residual looks like noise (1.3x)
        assert fit['residual_ratio'] > 3.0
    assert cause in fit['causes'], fit
    # "identified" means identified and fitting: nothing is offered as a payload
    assert not any(out['excitation']['identified'].values())


def test_an_unzeroed_sensor_with_bias_zero_is_named(tmp_path, noisy):
    path = _bag(tmp_path, sim.measured(noisy, UNZEROED))
    out, stderr = _identify(path, '--bias', 'zero', status=NOT_TRUSTED)
    _misfit(out, 'offset')
    assert 'warning: the fit is' in stderr and 'not zeroed' in stderr
    # the default estimates the offset: the right answer, and it fits
    out, _ = _identify(path)
    assert out['fit']['ok'] and errors_of(out)['mass'] < 1e-3


def errors_of(out):
    from fayet_ros.core.inertia import InertialParameters

    p = InertialParameters(out['mass'], np.array(out['com']), np.array(out['inertia']))
    t = out['truth']
    return errors(p, InertialParameters(t['mass'], np.array(t['com']), np.array(t['inertia'])))


def test_zero_gravity_is_named(tmp_path, noisy):
    out, stderr = _identify(_bag(tmp_path, noisy), '--gravity', '0', '0', '0', status=NOT_TRUSTED)
    _misfit(out, 'gravity')
    assert '|g| = 0.00' in stderr


# A z-down base frame and a robot on a wall: the gravity people set wrongly
# (the arm's: two reads of its joint states through the kinematics, ~10 s)
WRONG_GRAVITY = [
    pytest.param(
        bag, options, gravity, id=f'{bag}-{"_".join(gravity)}',
        marks=[pytest.mark.slow] if options else [],
    )
    for bag, options in (
        ('payload_noisy', ()), ('arm_noisy', ('--joint-states', '/joint_states'))
    )
    for gravity in (('0', '0', '9.81'), ('9.81', '0', '0'))
]  # fmt: skip


@pytest.mark.parametrize(('name', 'options', 'gravity'), WRONG_GRAVITY)
def test_a_gravity_flipped_or_turned_is_named(name, options, gravity):
    # the status of a misfit is not asserted (an exit status of its own is on its way)
    out = run_cli('fayet_identify', str(BAGS / name), '--json', '--gravity', *gravity, *options)
    assert 'error:' not in out.stderr, out.stderr
    res = json.loads(out.stdout)
    _misfit(res, 'gravity')
    named = [
        w for w in res['fit']['warnings']
        if 'gravity: the data fit --gravity 0 0 -9.81 (residual ratio' in w
        and f'not the {" ".join(gravity)} set' in w
    ]  # fmt: skip
    assert len(named) == 1, res['fit']['warnings']
    ratio = float(named[0].split('(residual ratio ')[1].split(')')[0])
    assert ratio < 3.0  # what "fits" means (FIT_RATIO)
    assert f'warning: {named[0]}' in out.stderr
    assert 'no usual cause does' not in out.stderr


@pytest.mark.slow
def test_a_tilted_base_frame_is_named_by_the_measured_force(tmp_path):
    # the base frame 16 deg off level: no axis fits, the mean measured force's direction does
    g = np.array([0.25, -0.15, -1.0])
    g *= 9.81 / np.linalg.norm(g)
    rec = sim.payload_experiment(
        duration=20.0, gravity=g, noise=NOISY, rng=np.random.default_rng(11)
    )
    out = run_cli('fayet_identify', _bag(tmp_path, rec), '--json')
    res = json.loads(out.stdout)
    _misfit(res, 'gravity')
    (line,) = [w for w in res['fit']['warnings'] if 'gravity: the data fit --gravity' in w]
    named = np.array([float(x) for x in line.split('--gravity ')[1].split(' (')[0].split()])
    # four digits printed: within 0.05 % of the truth
    np.testing.assert_allclose(named, g, rtol=0, atol=5e-4 * 9.81)
    # typed back, it fits
    out = run_cli('fayet_identify', _bag(tmp_path, rec, 'again'), '--json', '--gravity',
                  *(str(x) for x in named))  # fmt: skip
    again = json.loads(out.stdout)
    assert out.returncode == 0 and again['fit']['ok'], again['fit']
    assert errors_of(again)['mass'] < 1e-3


@pytest.mark.slow
def test_the_measured_gravity_of_good_recordings_is_the_one_set():
    # what orders the candidates and makes the node's suspect: near the gravity set on the
    # zeroed payloads, a little off with the arm's sensor offset (docs/method.md §3.16)
    from fayet_ros.pipeline.offline import identify_bag
    from fayet_ros.pipeline.robot_input import RobotInput

    for name, robot, wrench_frame, limit in (
        ('payload_noisy', None, 'body', 0.05),
        ('payload_world_noisy', None, 'world', 0.05),
        ('arm_noisy', RobotInput(joint_states='/joint_states'), 'body', 2.0),
    ):
        pre = replace(OFFLINE.preprocess, wrench_frame=wrench_frame)
        settings = replace(
            OFFLINE,
            preprocess=pre,
            estimator=replace(OFFLINE.estimator, bias=wrench_frame == 'body'),
        )
        res = identify_bag(str(BAGS / name), settings, robot=robot)
        g = res.measured_gravity
        assert g is not None and np.linalg.norm(g) == pytest.approx(9.81)
        angle = np.degrees(np.arccos(np.clip(g @ GRAVITY / 9.81**2, -1, 1)))
        assert angle < limit, (name, angle)
        assert res.estimate.fit.ok and 'gravity' not in res.estimate.fit.causes


def test_no_lowpass_on_noisy_data_is_named(tmp_path, noisy):
    out, _ = _identify(_bag(tmp_path, noisy), '--cutoff', '0', status=NOT_TRUSTED)
    _misfit(out, 'cutoff')


def test_sensor_axes_turned_about_z_are_named(tmp_path, noisy):
    turn = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    out, stderr = _identify(_bag(tmp_path, _turned(noisy, turn)), status=NOT_TRUSTED)
    _misfit(out, 'frame')
    assert "sensor's axes turned" in stderr


def test_a_world_frame_wrench_read_as_body_is_named(tmp_path):
    rec = payload_recording(seed=12, duration=20.0, noise=NOISY, wrench_frame='world')
    out, stderr = _identify(_bag(tmp_path, rec), status=NOT_TRUSTED)
    _misfit(out, 'frame')
    assert '--wrench-frame world' in stderr


def test_the_sign_is_found_by_default_and_named_when_forced(tmp_path, noisy):
    path = _bag(tmp_path, sim.measured(noisy, sim.Sensor(reaction=True)))
    out, _ = _identify(path)
    assert out['wrench_sign'] == -1 and out['fit']['ok']
    assert errors_of(out)['mass'] < 1e-3
    out, stderr = _identify(path, '--wrench-sign', 'body', status=NOT_TRUSTED)
    _misfit(out, 'sign')
    assert 'reports the reaction' in stderr


def test_a_clock_offset_not_estimated_is_named(tmp_path, noisy):
    rec = sim.measured(noisy, sim.Sensor(stamp_offset=0.004))
    out, _ = _identify(_bag(tmp_path, rec), '--time-offset', '0', status=NOT_TRUSTED)
    _misfit(out, 'clock')


def test_gravity_fit_on_the_samples_is_the_same_offline_and_by_windows(tmp_path, noisy):
    # the fit of the windows' estimates (--plot's) and of the final one agree on a good bag
    from fayet_ros.pipeline.offline import identify_bag

    path = _bag(tmp_path, noisy)
    res = identify_bag(path, replace(OFFLINE, window=1.0))
    ratios = [e.fit.residual_ratio for e in res.history[5:] if e.fit is not None]
    assert ratios and max(ratios) < 1.5 and min(ratios) > 0.5
    assert np.allclose(GRAVITY, res.settings.preprocess.gravity)
