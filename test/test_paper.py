"""The paper's section 5: the parallelepiped under a constant force at a corner, five
magnitudes, identified from bags written by the simulator (derivatives from the sampled
poses)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fayet_ros import sim
from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.core.solvers import SolverSettings
from fayet_ros.pipeline.offline import OFFLINE, identify_bag
from fayet_ros.pipeline.recordings import write_recording
from fayet_ros.preprocess.preprocessor import PreprocessSettings

# The paper's table: H_5, identified from five simulations (four decimals printed)
PAPER_H5 = np.array(
    [
        [0.0427, 0.0240, 0.0401, 0.1600],
        [0.0240, 0.0240, 0.0300, 0.1200],
        [0.0401, 0.0300, 0.0666, 0.2000],
        [0.1600, 0.1200, 0.2000, 0.8000],
    ]
)
# Noise-free, derivatives by the stencil (the errors reached: make accuracy)
ACCURACY = 1e-4
NO_FILTER = replace(OFFLINE, preprocess=PreprocessSettings(cutoff=0.0))


def _paper_bag(tmp_path, force):
    rec = sim.paper_experiment(force, gravity=[0.0, 0.0, -9.81], rng=np.random.default_rng(0))
    path = str(tmp_path / f'paper_{force:g}N')
    write_recording(rec, path)
    return path


@pytest.mark.parametrize('force', sim.PAPER_FORCES)
def test_paper_experiment_identifies_H(tmp_path, force):
    res = identify_bag(_paper_bag(tmp_path, force), NO_FILTER)
    H_true = sim.paper_parallelepiped().pseudo_inertia
    np.testing.assert_allclose(res.estimate.H, H_true, rtol=0, atol=ACCURACY)
    # and it reads like the paper's table to its four decimals (up to its rounding)
    np.testing.assert_allclose(res.estimate.H, PAPER_H5, rtol=0, atol=1.5e-4)
    moments = np.sort(res.parameters.principal_moments)
    # diag(0.02267, 0.02733, 0.01667): the paper prints 0.1667 for the third (its typo)
    np.testing.assert_allclose(moments, [0.016667, 0.022667, 0.027333], atol=1e-5)


def test_cg_cold_start_iterations_on_the_paper(tmp_path):
    settings = replace(
        NO_FILTER,
        estimator=EstimatorSettings(solver=SolverSettings(rtol=1e-9), force_weight=1.0),
    )
    res = identify_bag(_paper_bag(tmp_path, 3.0), settings)
    assert res.estimate.result.iterations <= 10  # the dimension of the space
