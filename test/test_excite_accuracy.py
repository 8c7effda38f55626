"""fayet_excite's accuracy claims, Monte Carlo over seeded noise draws on the bundled arm
(simulate_arm, the noise of the bundled recording) identified by fayet_identify's own
pipeline and defaults: the predicted standard deviations against the measured RMS errors,
and the designed motion against the bundled recording's hand-tuned Fourier motion under
that motion's own limits (scripts/excite_accuracy.py prints the same with more seeds)."""

from __future__ import annotations

from importlib import util
from pathlib import Path
import sys

import numpy as np
import pytest

from fayet_ros import sim
from fayet_ros.excite import design as de
from fayet_ros.excite.fourier import RestToRest
from fayet_ros.excite.information import WrenchNoise

_spec = util.spec_from_file_location(
    'excite_accuracy', Path(__file__).resolve().parents[1] / 'scripts' / 'excite_accuracy.py'
)
assert _spec is not None and _spec.loader is not None
acc = util.module_from_spec(_spec)
sys.modules['excite_accuracy'] = acc  # its dataclass looks itself up there
_spec.loader.exec_module(acc)

TRUTH = sim.arm_payload()


@pytest.mark.slow
def test_the_predicted_std_is_what_monte_carlo_measures(tmp_path):
    # 15 s designed under the bundled recording's limits, 16 noise draws
    d, _ = acc.design(15.0)
    assert d.check.ok, d.check.violations
    motion = acc.spline_of(d.motion, 100.0, str(tmp_path))
    err = acc.monte_carlo(motion, 15.0, list(range(1, 17)), str(tmp_path), 'mc')
    s = err.summary(TRUTH)
    pred = de.prediction_of(acc.chain(), d.motion, TRUTH, WrenchNoise())
    ratios = {
        'mass': s['mass_rms'] / pred.mass,
        'com': s['com_rms'] / pred.com_rms,
        'inertia': s['inertia_rms'] / pred.inertia_rms,
    }
    for name, r in ratios.items():
        assert 0.7 <= r <= 1.4, (name, ratios)


@pytest.mark.slow
def test_the_designed_motion_beats_the_hand_tuned_one(tmp_path):
    # the bar: 30 s, the hand-tuned motion's limits, inertia median <= 0.7x,
    # mass and COM <= 1.2x, every limit held
    ch = acc.chain()
    limits = acc.baseline_limits(ch)
    d, _ = acc.design(30.0)
    assert d.check.ok, d.check.violations
    t = np.linspace(0.0, 30.0, 300001)
    q, qd, qdd = d.motion.sample(t, 2)
    assert np.all(q >= limits.lower) and np.all(q <= limits.upper)
    assert np.all(np.abs(qd) <= limits.velocity) and np.all(np.abs(qdd) <= limits.acceleration)
    assert ch.transforms(q[::30])[:, 2, 3].min() >= limits.min_height
    seeds = list(range(101, 113))
    designed = acc.monte_carlo(acc.spline_of(d.motion, 100.0, str(tmp_path)), 30.0, seeds,
                               str(tmp_path), 'designed').summary(TRUTH)  # fmt: skip
    hand = acc.monte_carlo(acc.baseline(), 30.0, seeds, str(tmp_path), 'hand').summary(TRUTH)
    ratio = {k: designed[f'{k}_median'] / hand[f'{k}_median'] for k in ('mass', 'com', 'inertia')}
    assert ratio['inertia'] <= 0.7, ratio
    assert ratio['mass'] <= 1.2 and ratio['com'] <= 1.2, ratio


def test_simulate_records_the_trajectory_file(tmp_path):
    # fayet_simulate --scenario arm --trajectory: the recorded joint states follow the file's
    # motion (noise-free), at rest at both ends
    from support import run_cli

    from fayet_ros import bag
    from fayet_ros.excite import trajectory

    rest = RestToRest(np.array([2.0, 3.0, 5.0]))
    theta = np.random.default_rng(4).normal(size=(6, rest.size)) * 0.2
    duration = 10.0
    motion = rest.motion(acc.START, theta, duration)
    csv = tmp_path / 'm.csv'
    trajectory.write(trajectory.sample(motion, sim.JOINT_NAMES, 100.0), str(csv))
    out = run_cli('fayet_simulate', str(tmp_path / 'bag'), '--scenario', 'arm', '--trajectory',
                  str(csv))  # fmt: skip
    assert out.returncode == 0, out.stderr
    chunks = list(bag.iter_robot_chunks(tmp_path / 'bag', wrench_topic='/wrench',
                                              joint_states_topic='/joint_states'))  # fmt: skip
    stamps = np.concatenate([c.joint_states.stamps for c in chunks])
    q = np.concatenate([g.positions for c in chunks for g in c.joint_states.groups])
    t = (stamps - stamps[0]) * 1e-9
    assert t[-1] == pytest.approx(duration)
    np.testing.assert_allclose(q, motion.sample(t, 0)[0], atol=2e-6)  # a spline of 100 Hz
    bad = run_cli('fayet_simulate', str(tmp_path / 'bag2'), '--scenario', 'arm', '--trajectory',
                  str(csv), '--duration', '20')  # fmt: skip
    assert bad.returncode == 1 and 'longer than' in bad.stderr
