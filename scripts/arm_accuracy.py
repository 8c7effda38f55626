"""Offline accuracy on the noisy arm (fayet_ros.sim.arm): 40 s, joint states 500 Hz
(σ 2e-5 rad), wrench 1 kHz (σ 0.2 N / 0.01 N m, the bias of sim.ARM_SENSOR), from
/joint_states + the bag's URDF and from /tf + /tf_static, with the wrench stamps on time and
4 ms late (undone by the clock-offset estimate, --time-offset auto), over several seeds.

    python scripts/arm_accuracy.py [--seeds 1 2 3 4 5] [--offsets 0 0.004]

Prints one row per run (errors: mass relative, COM distance, inertia Frobenius relative, the
bias's largest component error) and the worst of each column per pose source and offset;
asserts nothing (the bars are tested in test/test_arm.py).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from fayet_ros import sim  # noqa: E402
from fayet_ros.pipeline.offline import OFFLINE, identify_bag  # noqa: E402
from fayet_ros.pipeline.recordings import write_arm_recording  # noqa: E402
from fayet_ros.pipeline.robot_input import RobotInput  # noqa: E402
from fayet_ros.report import as_json  # noqa: E402


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--seeds', type=int, nargs='+', default=[1, 2, 3, 4, 5])
    p.add_argument('--offsets', type=float, nargs='+', default=[0.0, 0.004])
    args = p.parse_args()
    # the bias and the clock offset estimated, as fayet_identify does by default
    settings = replace(OFFLINE, estimator=replace(OFFLINE.estimator, lag=True))
    print(f'{"source":>12} {"offset ms":>9} {"seed":>4} {"mass %":>8} {"COM mm":>8} '
          f'{"I %":>7} {"bias N":>7} {"bias Nm":>8}')  # fmt: skip
    worst: dict[tuple[str, float], np.ndarray] = {}
    with tempfile.TemporaryDirectory() as folder:
        for offset in args.offsets:
            for seed in args.seeds:
                rec = sim.arm_experiment(
                    noise=sim.ARM_NOISY,
                    sensor=replace(sim.ARM_SENSOR, stamp_offset=offset),
                    rng=np.random.default_rng(seed),
                )
                for kind in ('joint_states', 'tf'):
                    path = os.path.join(folder, f'{kind}_{seed}_{offset}')
                    write_arm_recording(rec, path, tf=kind == 'tf')
                    robot = (
                        RobotInput(joint_states='/joint_states')
                        if kind == 'joint_states'
                        else RobotInput(tf=True)
                    )
                    res = identify_bag(path, settings, robot=robot)
                    assert res.parameters is not None and res.estimate is not None
                    e = as_json.errors(res.parameters, rec.truth)
                    bf, bt = res.estimate.bias or (np.full(3, np.nan), np.full(3, np.nan))
                    row = np.array([
                        100 * e['mass_rel'], 1e3 * e['com_m'], 100 * e['inertia_rel'],
                        float(np.abs(bf - rec.sensor.bias_force).max()),
                        float(np.abs(bt - rec.sensor.bias_torque).max()),
                    ])  # fmt: skip
                    key = (kind, offset)
                    worst[key] = np.maximum(worst.get(key, row), row)
                    print(f'{kind:>12} {1e3 * offset:9.1f} {seed:4d} {row[0]:8.4f} '
                          f'{row[1]:8.4f} {row[2]:7.3f} {row[3]:7.4f} {row[4]:8.5f}')  # fmt: skip
    print('\nworst over the seeds')
    for (kind, offset), row in worst.items():
        print(f'{kind:>12} {1e3 * offset:9.1f} {"max":>4} {row[0]:8.4f} {row[1]:8.4f} '
              f'{row[2]:7.3f} {row[3]:7.4f} {row[4]:8.5f}')  # fmt: skip
    return 0


if __name__ == '__main__':
    sys.exit(main())
