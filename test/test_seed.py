"""The seed's section 5: the parallelepiped under a constant force at a corner, five magnitudes,
identified from bags written by the simulator (derivatives from the sampled poses)."""

from __future__ import annotations

import numpy as np
import pytest

from fayet_ros import cli, simulate
from fayet_ros.estimator import EstimatorSettings, SolverSettings
from fayet_ros.kinematics import PreprocessSettings

# The seed's table: H_5, identified from five simulations (four decimals printed)
SEED_H5 = np.array(
    [
        [0.0427, 0.0240, 0.0401, 0.1600],
        [0.0240, 0.0240, 0.0300, 0.1200],
        [0.0401, 0.0300, 0.0666, 0.2000],
        [0.1600, 0.1200, 0.2000, 0.8000],
    ]
)


@pytest.mark.parametrize('force', simulate.SEED_FORCES)
def test_seed_experiment_identifies_H(tmp_path, force):
    rec = simulate.seed_experiment(force, gravity=[0.0, 0.0, -9.81], rng=np.random.default_rng(0))
    path = str(tmp_path / f'seed_{force:g}N')
    cli.recording_to_bag(rec, path)
    res = cli.identify_bag(path, preprocess=PreprocessSettings(cutoff=0.0))
    H_true = simulate.seed_parallelepiped().pseudo_inertia
    np.set_printoptions(precision=5, suppress=True)
    print(f'\nF = {force:g} N, {res.samples} samples, {res.iterations} CG iterations\n'
          f'H identified:\n{res.H}\nmax |H - H_true| = {np.abs(res.H - H_true).max():.2e}')
    np.testing.assert_allclose(res.H, H_true, rtol=0, atol=1e-4)
    # and it reads like the seed's table to its four decimals (up to its rounding)
    np.testing.assert_allclose(res.H, SEED_H5, rtol=0, atol=1.5e-4)
    moments = np.sort(res.parameters.principal_moments)
    np.testing.assert_allclose(moments, [0.016667, 0.022667, 0.027333], atol=1e-5)


def test_cg_cold_start_iterations_on_seed(tmp_path):
    rec = simulate.seed_experiment(3.0, gravity=[0.0, 0.0, -9.81], rng=np.random.default_rng(0))
    path = str(tmp_path / 'seed')
    cli.recording_to_bag(rec, path)
    res = cli.identify_bag(
        path,
        preprocess=PreprocessSettings(cutoff=0.0),
        estimator=EstimatorSettings(solver=SolverSettings(rtol=1e-9), force_weight=1.0),
        window=1e9,  # one cold solve at the end
    )
    assert res.iterations <= 10
