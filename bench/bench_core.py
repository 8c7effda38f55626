"""Figures of the numeric core whose properties the tests check (the figures are not bars):

- conjugate gradients warm-started from the previous window against a cold start, on the
  same sums (test/test_estimator.py: warm never takes more, fewer on the whole): the mean
  iterations over the 1 s windows of a 20 s noisy payload recording (seed 11, the paper's J)
- light, slender tools under F/T noise (test/test_consistency.py: H > 0, the constrained
  estimate never farther from the truth than least squares in the metric of J): the inertia
  errors of five seeds each, constrained and unconstrained
- the reported standard deviations against the Cramér–Rao bound of a known case
  (test/test_uncertainty.py: within the spread of a 300-block estimate): the ratio at 30 s and
  at 300 s of data

    python bench/bench_core.py

Prints figures; asserts nothing.
"""

from __future__ import annotations

from pathlib import Path
import sys

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from fayet_ros import sim  # noqa: E402
from fayet_ros.core import solvers  # noqa: E402
from fayet_ros.core.estimator import Estimator, EstimatorSettings  # noqa: E402
from fayet_ros.core.inertia import InertialParameters, check_consistency  # noqa: E402
from fayet_ros.preprocess.preprocessor import Preprocessor, Samples  # noqa: E402
from fayet_ros.report import as_json  # noqa: E402

GRAVITY = np.array([0.0, 0.0, -9.81])
IU = np.triu_indices(3)


def samples_of(rec: sim.Recording) -> Samples:
    pre = Preprocessor()
    pre.push_poses(rec.pose_stamps, rec.positions, rec.quaternions)
    pre.push_wrenches(rec.wrench_stamps, rec.forces, rec.torques)
    return pre.finish()


def solved(samples: Samples, settings: EstimatorSettings = EstimatorSettings()) -> Estimator:
    est = Estimator(settings)
    est.update(samples.Psi, samples.Gamma, samples.weights)
    est.solve()
    return est


def warm_and_cold() -> None:
    rec = sim.payload_experiment(
        duration=20.0, gravity=GRAVITY, noise=sim.NOISY, rng=np.random.default_rng(11)
    )
    s = samples_of(rec)
    est = Estimator(EstimatorSettings(force_weight=1.0, consistent=False))
    warm, cold = [], []
    for i in range(0, len(s), 200):  # 1 s of 200 Hz samples
        k = slice(i, min(i + 200, len(s)))
        est.update(s.Psi[k], s.Gamma[k], s.weights[k])
        if est.sums.duration < 3.0:
            continue
        cold.append(solvers.solve(est.sums).iterations)
        warm.append(est.solve().iterations)
    print(
        f'CG iterations over {len(warm)} windows of 1 s (20 s noisy payload, seed 11): '
        f'warm-started {np.mean(warm):.2f} on average, cold {np.mean(cold):.2f}'
    )


def light_tools() -> None:
    noise = sim.Noise(position=1e-4, orientation=1e-3, force=0.05, torque=0.002)
    for name, body in (
        ('tool 10 g', sim.light_tool_body()),
        ('file 20 g', sim.needle_file_body()),
    ):
        errors, unconstrained, inconsistent = [], [], 0
        for seed in range(1, 6):
            rec = sim.payload_experiment(
                duration=20.0, gravity=GRAVITY, noise=noise, rng=np.random.default_rng(seed),
                body=body,
            )  # fmt: skip
            est = solved(samples_of(rec))
            H_u = est.result.H if est.result is not None else est.H
            assert est.parameters is not None
            errors.append(as_json.errors(est.parameters, body)['inertia_rel'])
            inconsistent += not check_consistency(H_u).consistent
            if H_u[3, 3] > 0:
                p_u = InertialParameters.from_pseudo_inertia(H_u)
                unconstrained.append(as_json.errors(p_u, body)['inertia_rel'])
        print(
            f'{name}: inertia error worst {100 * max(errors):.2f} % (seeds 1-5: '
            + ', '.join(f'{100 * e:.2f}' for e in errors)
            + f' %); least squares inconsistent in {inconsistent} of 5, its errors '
            + ', '.join(f'{100 * e:.2f}' for e in unconstrained)
            + ' %'
        )


def std_against_the_bound() -> None:
    body = sim.payload_body()
    motion = sim.SumOfSines.robot_excitation(np.random.default_rng(0))
    sf, st = 0.2, 0.01
    for seconds in (30.0, 300.0):
        rec = sim.record(
            body, motion.sample, duration=seconds, pose_rate=125.0, wrench_rate=250.0,
            gravity=GRAVITY, noise=sim.Noise(force=sf, torque=st),
            rng=np.random.default_rng(7),
        )  # fmt: skip
        samples = motion.sample((rec.wrench_stamps - rec.wrench_stamps[0]) / 1e9)
        v0 = np.concatenate([[body.mass], body.com, body.inertia[IU]])
        fisher = np.zeros((10, 10))
        columns = []
        for i in range(10):
            h = 1e-6 * max(abs(v0[i]), 1e-3)
            cols = []
            for sign in (1.0, -1.0):
                v = v0.copy()
                v[i] += sign * h
                inertia = np.zeros((3, 3))
                inertia[IU] = v[4:]
                p = InertialParameters(v[0], v[1:4], inertia + np.triu(inertia, 1).T)
                cols.append(sim.inverse_dynamics(p, samples, GRAVITY))
            columns.append(
                np.concatenate(
                    [
                        ((cols[0][0] - cols[1][0]) / (2 * h) / sf).ravel(),
                        ((cols[0][1] - cols[1][1]) / (2 * h) / st).ravel(),
                    ]
                )  # fmt: skip
            )
        A = np.stack(columns, axis=1)
        fisher = A.T @ A
        crb = np.sqrt(np.diag(np.linalg.inv(fisher)))
        u = solved(samples_of(rec)).uncertainty()
        assert u is not None
        std = np.concatenate([[u.std_mass], u.std_com, u.std_inertia[IU]])
        ratio = std / crb
        print(
            f'{seconds:g} s ({u.blocks} blocks): reported std / Cramér–Rao bound '
            f'{np.exp(np.mean(np.log(ratio))):.3f} (geometric mean of the ten; '
            f'{ratio.min():.2f} .. {ratio.max():.2f}; small-sample factor k / (k - n) = '
            f'{u.blocks / (u.blocks - 10):.3f} on the variance)'
        )


def main() -> int:
    warm_and_cold()
    light_tools()
    std_against_the_bound()
    return 0


if __name__ == '__main__':
    sys.exit(main())
