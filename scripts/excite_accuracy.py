"""fayet_excite on the bundled arm: a motion designed under the limits of the bundled
recording's hand-tuned Fourier motion (its range, peak speed and acceleration per joint, its
lowest sensor height), against that motion itself, both over the same duration, identified by
fayet_identify's pipeline (its defaults: offset and clock offset estimated) from simulated
recordings (simulate_arm: joints 2e-5 rad, wrench 0.2 N / 0.01 N m, the biased sensor) over
seeded noise draws; the designed motion is recorded as fayet_simulate --trajectory records it
(its CSV at 100 Hz, a cubic spline).

    python scripts/excite_accuracy.py [--duration 30] [--seeds 1 2 ... 20]
                                      [--criterion inertia|d-optimal]

Prints the design's time (wall and CPU), its peaks against the limits, per motion the median
and RMS errors of mass, COM and inertia (Frobenius, relative) and the predicted standard
deviations, and the ratios designed / hand-tuned; asserts nothing (the bars are tested in
test/test_excite_accuracy.py).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from fayet_ros import sim  # noqa: E402
from fayet_ros.cli.identify import identify_parser  # noqa: E402
from fayet_ros.cli.options import pipeline_settings, robot_input  # noqa: E402
from fayet_ros.excite import design as de  # noqa: E402
from fayet_ros.excite import trajectory  # noqa: E402
from fayet_ros.excite.information import CRITERIA, WrenchNoise  # noqa: E402
from fayet_ros.excite.limits import Limits, Sampled  # noqa: E402
from fayet_ros.pipeline.offline import identify_bag  # noqa: E402
from fayet_ros.pipeline.recordings import write_arm_recording  # noqa: E402
from fayet_ros.robot.urdf import parse_urdf  # noqa: E402

#: The bundled recording's motion (scripts/make_bags.py: seed 1)
BASELINE_SEED = 1
START = np.array([0.0, -1.7, 1.6, -1.5, -1.4, 0.0])


def chain():  # noqa: ANN201 - fayet_ros.robot.model.Chain
    return parse_urdf(sim.urdf_text()).chain('world', sim.SENSOR)


def baseline() -> sim.FourierTrajectory:
    return sim.FourierTrajectory.random(np.random.default_rng(BASELINE_SEED))


def baseline_limits(ch) -> Limits:  # noqa: ANN001
    """The hand-tuned motion's range [min, max], peak |qd| and |qdd| per joint and the lowest
    height of the sensor's origin, sampled at 2 kHz over its 10 s period."""
    t = np.linspace(0.0, 10.0, 20001)
    q, qd, qdd = baseline().sample(t)
    z = ch.transforms(q)[:, 2, 3]
    return Limits(q.min(0), q.max(0), np.abs(qd).max(0), np.abs(qdd).max(0), float(z.min()))


@dataclass
class Errors:
    """Per seed: mass error [kg], COM error (3,) [m], inertia error (3, 3) [kg m²]."""

    mass: list[float]
    com: list[np.ndarray]
    inertia: list[np.ndarray]

    def summary(self, truth) -> dict[str, float]:  # noqa: ANN001
        m = np.abs(self.mass)
        c = np.linalg.norm(self.com, axis=1)
        i = np.linalg.norm(self.inertia, axis=(1, 2))
        return {
            'mass_median': float(np.median(m)) / truth.mass,
            'com_median': float(np.median(c)),
            'inertia_median': float(np.median(i)) / float(np.linalg.norm(truth.inertia)),
            'mass_rms': float(np.sqrt(np.mean(m**2))),
            'com_rms': float(np.sqrt(np.mean(c**2))),
            'inertia_rms': float(np.sqrt(np.mean(i**2))),
        }


def identify(rec: sim.ArmRecording, folder: str, name: str):  # noqa: ANN201
    """fayet_identify's estimate (its defaults) of a recording written as a bag."""
    path = os.path.join(folder, name)
    write_arm_recording(rec, path, compress=False)
    args = identify_parser().parse_args([path, '--joint-states', '/joint_states'])
    res = identify_bag(path, pipeline_settings(args), robot=robot_input(args))
    assert res.parameters is not None
    return res.parameters


def monte_carlo(
    motion: sim.JointMotion, duration: float, seeds: list[int], folder: str, tag: str
) -> Errors:
    """The errors of fayet_identify on the arm recorded along ``motion`` over the seeds."""
    out = Errors([], [], [])
    for seed in seeds:
        rec = sim.arm_experiment(
            duration=duration,
            noise=sim.ARM_NOISY,
            sensor=sim.ARM_SENSOR,
            rng=np.random.default_rng(seed),
            trajectory=motion,
        )
        est = identify(rec, folder, f'{tag}_{seed}')
        out.mass.append(est.mass - rec.truth.mass)
        out.com.append(est.com - rec.truth.com)
        out.inertia.append(est.inertia - rec.truth.inertia)
    return out


def spline_of(motion: Sampled, rate: float, folder: str) -> sim.SplineTrajectory:
    """The motion as fayet_simulate --trajectory records it: its CSV at ``rate``, read back."""
    names = sim.JOINT_NAMES
    path = os.path.join(folder, 'designed.csv')
    trajectory.write(trajectory.sample(motion, names, rate), path)
    t, read_names, q = trajectory.read_csv(path)
    assert read_names == names
    return sim.SplineTrajectory(t, q)


def design(duration: float, criterion: str = 'inertia') -> tuple[de.Design, float]:
    """The designed motion under the baseline's limits (default settings but the criterion,
    the default payload guess) and the CPU seconds it took."""
    ch = chain()
    cpu = time.process_time()
    settings = replace(de.DesignSettings(), duration=duration, criterion=criterion)
    d = de.design_motion(ch, START, baseline_limits(ch), settings=settings)
    return d, time.process_time() - cpu


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=30.0)
    p.add_argument('--seeds', type=int, nargs='+', default=list(range(1, 21)))
    p.add_argument('--criterion', choices=CRITERIA, default='inertia')
    args = p.parse_args()
    ch = chain()
    limits = baseline_limits(ch)
    d, cpu = design(args.duration, args.criterion)
    print(f'design ({args.criterion}) of {args.duration:g} s: {d.seconds:.1f} s wall, '
          f'{cpu:.1f} s CPU, {d.iterations} SLSQP iterations ({d.message}); limits hold: '
          f'{d.check.ok}')  # fmt: skip
    print('peak speed / limit       ', np.round(d.check.velocity / limits.velocity, 3))
    print('peak acceleration / limit', np.round(d.check.acceleration / limits.acceleration, 3))
    print(f'lowest height {d.check.height:.4f} m (limit {limits.min_height:.4f} m)')
    truth = sim.arm_payload()
    rows = {}
    with tempfile.TemporaryDirectory() as folder:
        motions = {'hand-tuned': baseline(), 'designed': spline_of(d.motion, 100.0, folder)}
        for name, motion in motions.items():
            rows[name] = monte_carlo(motion, args.duration, args.seeds, folder, name)
    pred = {
        'hand-tuned': de.prediction_of(ch, de.example_motion(START, limits), truth,
                                       WrenchNoise(), duration=args.duration),
        'designed': de.prediction_of(ch, d.motion, truth, WrenchNoise()),
    }  # fmt: skip
    print(
        f'\n{len(args.seeds)} seeds, {args.duration:g} s each; medians (mass relative, COM mm, '
        'inertia relative) | RMS against predicted std (mass g, COM mm, inertia kg m^2)'
    )
    summaries = {}
    for name, err in rows.items():
        s = summaries[name] = err.summary(truth)
        pr = pred[name]
        print(f'{name:>10}: {100 * s["mass_median"]:.4f} % {1e3 * s["com_median"]:.4f} mm '
              f'{100 * s["inertia_median"]:.3f} % | mass {1e3 * s["mass_rms"]:.4f} / '
              f'{1e3 * pr.mass:.4f}, COM {1e3 * s["com_rms"]:.4f} / {1e3 * pr.com_rms:.4f}, '
              f'inertia {s["inertia_rms"]:.3e} / {pr.inertia_rms:.3e}')  # fmt: skip
    a, b = summaries['designed'], summaries['hand-tuned']
    print(
        f'designed / hand-tuned medians: mass {a["mass_median"] / b["mass_median"]:.3f}, '
        f'COM {a["com_median"] / b["com_median"]:.3f}, '
        f'inertia {a["inertia_median"] / b["inertia_median"]:.3f}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
