"""The sensor's offset, estimated jointly with H: accuracy, what ignoring it costs, what it
costs on a zeroed sensor, and tracking a drifting offset with forgetting."""

from __future__ import annotations

from dataclasses import replace
import json

import numpy as np
import pytest
from support import NOISY, errors, estimate, payload_body, payload_recording, preprocess, run_cli

from fayet_ros import sim
from fayet_ros.core.estimator import Estimator, EstimatorSettings
from fayet_ros.pipeline.config import PipelineSettings

BIAS_FORCE = (2.0, -1.5, 3.0)  # N: an un-zeroed sensor
BIAS_TORQUE = (0.1, -0.05, 0.08)  # N m


@pytest.fixture(scope='module')
def biased_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('bias') / 'biased'
    proc = run_cli(
        'fayet_simulate', str(path), '--noisy', '--seed', '3',
        '--bias-force', *map(str, BIAS_FORCE), '--bias-torque', *map(str, BIAS_TORQUE),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return path


def _identify(path, *options, status=0):
    proc = run_cli('fayet_identify', str(path), '--json', *options)
    assert proc.returncode == status, proc.stderr
    return json.loads(proc.stdout)


def test_bias_is_estimated_with_the_inertia(biased_bag):
    out = _identify(biased_bag)  # body-frame wrench: estimated by default
    e = out['error']
    assert e['mass_rel'] <= 1e-3 and e['com_m'] <= 0.5e-3 and e['inertia_rel'] <= 1e-2, e
    assert out['bias']['estimated'] is True
    for part, true, tol in (('force', BIAS_FORCE, 0.05), ('torque', BIAS_TORQUE, 0.005)):
        got, std = np.array(out['bias'][part]), np.array(out['std']['bias'][part])
        assert np.all(np.abs(got - true) <= tol), (part, got)
        assert np.all(np.abs(got - true) <= 3 * std), (part, got, std)


def test_ignoring_the_bias_costs_the_mass_and_inertia(biased_bag):
    out = _identify(biased_bag, '--bias', 'zero', status=3)  # the fit fails: exit status 3
    assert out['bias']['estimated'] is False
    assert out['error']['mass_rel'] > 0.05 and out['error']['inertia_rel'] > 0.2, out['error']


def test_bias_estimate_needs_body_axes(biased_bag):
    proc = run_cli(
        'fayet_identify', str(biased_bag), '--wrench-frame', 'world', '--bias', 'estimate'
    )
    assert proc.returncode == 2  # options that exclude each other: a usage error
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: ') and 'world' in lines[0]


# README and docs: on a zeroed sensor, estimating the offset costs accuracy (six more unknowns).
# The bar: at most 20 % of the inertia's accuracy (RMS error over 10 noise draws).
def test_a_zeroed_sensor_loses_little_inertia_accuracy():
    body = payload_body()
    rms = {}
    for bias in (False, True):
        e = [errors(estimate(preprocess(payload_recording(seed=s, noise=NOISY)), bias=bias)
                    .parameters, body) for s in range(1, 11)]  # fmt: skip
        rms[bias] = {k: float(np.sqrt(np.mean([x[k] ** 2 for x in e]))) for k in e[0]}
    assert rms[True]['inertia'] <= 1.2 * rms[False]['inertia'], rms
    assert rms[True]['mass'] <= 2e-4 and rms[True]['com'] <= 5e-5, rms  # still far below bars


@pytest.mark.slow
def test_forgetting_tracks_a_drifting_bias():
    # 3 minutes, the offset drifting 2 mN/s (0.36 N in all: a sensor warming up). With a
    # half-life of 15 s the estimate lags by about drift x half_life / ln 2 = 0.04 N; without
    # forgetting by half the recording, 0.18 N. The samples go into the estimator 1 s at a
    # time, as the pipeline's windows put them (forgetting acts at each update), and are
    # solved once at the end.
    drift = (0.002, -0.001, 0.0015)
    rec = payload_recording(seed=4, duration=180.0, noise=NOISY)
    sensor = sim.Sensor(bias_force=BIAS_FORCE, bias_torque=BIAS_TORQUE, drift_force=drift)
    rec = sim.measured(rec, sensor)
    end_force = sensor.bias_at(np.array([180.0]))[0][0]
    samples = preprocess(rec)
    seconds = (samples.stamps - rec.pose_stamps[0]) // 1_000_000_000
    lag = {}
    for half_life in (0.0, 15.0):
        est = Estimator(EstimatorSettings(bias=True, half_life=half_life))
        for second in np.unique(seconds):
            k = seconds == second
            est.update(samples.Psi[k], samples.Gamma[k], samples.weights[k])
        est.solve()
        assert est.bias is not None and est.parameters is not None
        lag[half_life] = float(np.linalg.norm(est.bias[0] - end_force))
        e = errors(est.parameters, rec.truth)
        assert e['mass'] <= 2e-3 and e['inertia'] <= 2e-2, (half_life, e)
    assert lag[15.0] <= 0.08 < lag[0.0], lag


def test_bias_is_a_restarting_setting():
    a = PipelineSettings()
    b = replace(a, estimator=replace(a.estimator, bias=True))
    assert a.restarts(b) and not a.restarts(replace(a, window=2.0))
