"""A designed motion as a robot stack takes it: samples at a rate, the CSV and
trajectory_msgs/JointTrajectory YAML files, and the JSON report.

- CSV: a header ``t`` then one column per joint name (the chain's joints, base to tip), one
  row per sample, uniform in t at the output rate from 0 to the duration, positions in rad
  (m for a prismatic joint); :func:`read_csv` reads it back and checks it
- YAML: the fields of a ``trajectory_msgs/JointTrajectory`` (header, joint_names, points with
  positions, velocities, accelerations, effort, time_from_start {sec, nanosec}) as a
  controller's topic takes it; the stamp is zero (start now)

Numpy only; the YAML is written by hand (one line per point, the order of the message's
fields) and read by any YAML parser.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.stamps import NS
from fayet_ros.excite.information import Prediction
from fayet_ros.excite.limits import LimitCheck, Limits, Sampled

__all__ = [
    'TrajectoryError',
    'Samples',
    'sample',
    'csv_text',
    'yaml_text',
    'write',
    'read_csv',
    'prediction_json',
    'check_json',
    'limits_json',
]

# speeds and accelerations below this at an end are rounding of a motion at rest there
_REST = 1e-9


class TrajectoryError(Exception):
    """A trajectory file that cannot be written or read as asked."""


@dataclass(frozen=True, eq=False)
class Samples:
    """A motion sampled uniformly: ``t`` (n,) [s], ``positions``, ``velocities``,
    ``accelerations`` (n, k), ``names`` (k,) of the joints."""

    t: NDArray[np.float64]
    names: tuple[str, ...]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    accelerations: NDArray[np.float64]


def sample(motion: Sampled, names: Sequence[str], rate: float) -> Samples:
    """``motion`` at ``rate`` [Hz] from 0 to its duration (a whole number of periods of
    1/rate: the duration must be one)."""
    steps = motion.duration * rate
    n = int(round(steps))
    if n < 1 or abs(steps - n) > 1e-6 * max(1.0, steps):
        raise TrajectoryError(
            f'expected a duration that is a whole number of samples at {rate:g} Hz, got '
            f'{motion.duration:g} s'
        )
    t = np.arange(n + 1) / rate
    q, qd, qdd = motion.sample(t, 2)
    for row in (0, -1):
        # at rest at an end: exact zeros, not the series' rounding (1e-16)
        if np.abs(qd[row]).max() < _REST and np.abs(qdd[row]).max() < _REST:
            qd[row] = qdd[row] = 0.0
    return Samples(t, tuple(names), q, qd, qdd)


def _number(x: float) -> str:
    return repr(float(x)) if x != 0 else '0.0'


def csv_text(s: Samples) -> str:
    """The CSV of the module docstring."""
    lines = [','.join(('t', *s.names))]
    for t, row in zip(s.t, s.positions, strict=True):
        lines.append(','.join([f'{t:.6f}', *(f'{v:.12g}' for v in row)]))
    return '\n'.join(lines) + '\n'


def _duration(t: float) -> str:
    ns = int(round(t * NS))
    return f'{{sec: {ns // NS}, nanosec: {ns % NS}}}'


def yaml_text(s: Samples) -> str:
    """The trajectory_msgs/JointTrajectory of the module docstring, as YAML."""

    def flow(row: NDArray[np.float64]) -> str:
        return '[' + ', '.join(_number(v) for v in row) + ']'

    lines = [
        '# trajectory_msgs/JointTrajectory (fayet_excite)',
        'header:',
        '  stamp: {sec: 0, nanosec: 0}',
        "  frame_id: ''",
        'joint_names: [' + ', '.join(f"'{n}'" for n in s.names) + ']',
        'points:',
    ]
    for i in range(s.t.shape[0]):
        lines.append(
            f'- {{positions: {flow(s.positions[i])}, velocities: {flow(s.velocities[i])}, '
            f'accelerations: {flow(s.accelerations[i])}, effort: [], '
            f'time_from_start: {_duration(float(s.t[i]))}}}'
        )
    return '\n'.join(lines) + '\n'


def write(s: Samples, path: str) -> str:
    """Write ``s`` to ``path`` as CSV (``.csv``) or YAML (``.yaml``, ``.yml``); the kind."""
    ext = os.path.splitext(path)[1].lower()
    if ext == '.csv':
        text, kind = csv_text(s), 'csv'
    elif ext in ('.yaml', '.yml'):
        text, kind = yaml_text(s), 'yaml'
    else:
        raise TrajectoryError(f'expected --out FILE.csv or FILE.yaml, got {path!r}')
    try:
        with open(path, 'w', encoding='utf-8') as f:
            f.write(text)
    except OSError as err:
        raise TrajectoryError(f'cannot write {path!r}: {err.strerror or err}') from None
    return kind


def read_csv(path: str) -> tuple[NDArray[np.float64], tuple[str, ...], NDArray[np.float64]]:
    """``t`` (n,), the joint names and positions (n, k) of a CSV trajectory (module
    docstring): the header starts with ``t``, the times rise uniformly from 0."""
    try:
        with open(path, encoding='utf-8') as f:
            header = f.readline().strip()
            rows = [line.strip() for line in f if line.strip()]
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise TrajectoryError(f'cannot read trajectory {path!r}: {reason}') from None
    names = tuple(h.strip() for h in header.split(','))
    if len(names) < 2 or names[0] != 't':
        raise TrajectoryError(f'{path}: expected a header "t,<joint>,..." , got {header[:80]!r}')
    try:
        data = np.array([[float(v) for v in row.split(',')] for row in rows], dtype=np.float64)
    except ValueError as err:
        raise TrajectoryError(f'{path}: expected numbers in every row ({err})') from None
    if data.ndim != 2 or data.shape[0] < 4 or data.shape[1] != len(names):
        raise TrajectoryError(
            f'{path}: expected at least 4 rows of {len(names)} numbers, got {data.shape}'
        )
    if not np.all(np.isfinite(data)):
        raise TrajectoryError(f'{path}: expected finite numbers only')
    t = data[:, 0]
    dt = np.diff(t)
    if abs(t[0]) > 1e-9 or not np.all(dt > 0) or np.ptp(dt) > 1e-3 * dt.mean() + 2e-6:
        raise TrajectoryError(f'{path}: expected times rising uniformly from 0')
    return t, names[1:], data[:, 1:]


# ---------------------------------------------------------------------------- JSON
def _finite(x: Any) -> Any:
    """JSON numbers: floats as they are, infinite or NaN as None, arrays as lists."""
    if isinstance(x, np.ndarray):
        return [_finite(v) for v in x.tolist()]
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def prediction_json(p: Prediction) -> dict[str, Any]:
    """The predicted standard deviations (None where not identified)."""
    return {
        'mass': _finite(p.mass),
        'com': _finite(p.com),
        'inertia': _finite(p.inertia),
        'bias': {'force': _finite(p.bias_force), 'torque': _finite(p.bias_torque)},
        'time_offset': _finite(p.time_offset),
        'com_rms': _finite(p.com_rms),
        'inertia_rms': _finite(p.inertia_rms),
        'inertia_relative': _finite(p.inertia_relative),
    }


def check_json(c: LimitCheck) -> dict[str, Any]:
    """Peaks of the dense check: per joint, and the lowest height of the body's origin."""
    return {
        'peak_velocity': _finite(c.velocity),
        'peak_acceleration': _finite(c.acceleration),
        'position_min': _finite(c.q_min),
        'position_max': _finite(c.q_max),
        'lowest_height': _finite(c.height),
        'limits_hold': c.ok,
        'violations': list(c.violations),
    }


def limits_json(limits: Limits) -> dict[str, Any]:
    return {
        'lower': _finite(limits.lower),
        'upper': _finite(limits.upper),
        'velocity': _finite(limits.velocity),
        'acceleration': _finite(limits.acceleration),
        'min_height': limits.min_height,
    }
