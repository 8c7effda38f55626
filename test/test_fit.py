"""Never confidently wrong: the fit check names what a user got wrong (issue: the table of
misuses), and says nothing on good recordings."""

from __future__ import annotations

from dataclasses import replace
import json

import numpy as np
import pytest
from support import BAGS, GRAVITY, NOISY, errors, payload_recording, run_cli

from fayet_ros import simulate
from fayet_ros.offline import OFFLINE, write_recording

UNZEROED = simulate.Sensor(bias_force=(3.0, 0.0, 0.0), bias_torque=(0.1, 0.0, 0.0))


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
    rec = simulate.measured(payload_recording(seed=5, duration=duration, noise=NOISY), UNZEROED)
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
    path = _bag(tmp_path, simulate.measured(noisy, UNZEROED))
    out, stderr = _identify(path, '--bias', 'zero', status=NOT_TRUSTED)
    _misfit(out, 'offset')
    assert 'warning: the fit is' in stderr and 'not zeroed' in stderr
    # the default estimates the offset: the right answer, and it fits
    out, _ = _identify(path)
    assert out['fit']['ok'] and errors_of(out)['mass'] < 1e-3


def errors_of(out):
    from fayet_ros.inertia import InertialParameters

    p = InertialParameters(out['mass'], np.array(out['com']), np.array(out['inertia']))
    t = out['truth']
    return errors(p, InertialParameters(t['mass'], np.array(t['com']), np.array(t['inertia'])))


def test_zero_gravity_is_named(tmp_path, noisy):
    out, stderr = _identify(_bag(tmp_path, noisy), '--gravity', '0', '0', '0', status=NOT_TRUSTED)
    _misfit(out, 'gravity')
    assert '|g| = 0.00' in stderr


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
    path = _bag(tmp_path, simulate.measured(noisy, simulate.Sensor(reaction=True)))
    out, _ = _identify(path)
    assert out['wrench_sign'] == -1 and out['fit']['ok']
    assert errors_of(out)['mass'] < 1e-3
    out, stderr = _identify(path, '--wrench-sign', 'body', status=NOT_TRUSTED)
    _misfit(out, 'sign')
    assert 'reports the reaction' in stderr


def test_a_clock_offset_not_estimated_is_named(tmp_path, noisy):
    rec = simulate.measured(noisy, simulate.Sensor(stamp_offset=0.004))
    out, _ = _identify(_bag(tmp_path, rec), '--time-offset', '0', status=NOT_TRUSTED)
    _misfit(out, 'clock')


def test_gravity_fit_on_the_samples_is_the_same_offline_and_by_windows(tmp_path, noisy):
    # the fit of the windows' estimates (--plot's) and of the final one agree on a good bag
    from fayet_ros.offline import identify_bag

    path = _bag(tmp_path, noisy)
    res = identify_bag(path, replace(OFFLINE, window=1.0))
    ratios = [e.fit.residual_ratio for e in res.history[5:] if e.fit is not None]
    assert ratios and max(ratios) < 1.5 and min(ratios) > 0.5
    assert np.allclose(GRAVITY, res.settings.preprocess.gravity)
