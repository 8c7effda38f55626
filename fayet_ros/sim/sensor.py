"""What a real F/T sensor does to the wrench it measures: the sign it reports, an offset
and its drift, late stamps (:class:`Sensor`, applied by :func:`measured`), and its
converter's resolution (:func:`quantise`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.sim.recording import Recording

__all__ = ['Sensor', 'measured', 'quantise']


@dataclass(frozen=True)
class Sensor:
    """What a real F/T sensor does to the wrench it measures (applied by :func:`measured`).

    - ``bias_force`` [N], ``bias_torque`` [N m] (3,): a constant offset in the sensor's axes
      (the recorded wrench's), as an un-zeroed sensor reads; ``drift_force`` [N/s] and
      ``drift_torque`` [N m/s]: a slow linear change of it (temperature)
    - ``reaction``: the sensor reports the load on itself (the reaction), the sign of most
      F/T sensors: recorded = -(wrench on the body) + offset
    - ``stamp_offset`` [s]: added to the wrench stamps (a sensor whose stamps are late: > 0)
    """

    bias_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bias_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drift_torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reaction: bool = False
    stamp_offset: float = 0.0

    def bias_at(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(force, torque) offsets (n, 3) at times t [s from the start of the recording]."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        force = np.asarray(self.bias_force) + t * np.asarray(self.drift_force)
        torque = np.asarray(self.bias_torque) + t * np.asarray(self.drift_torque)
        return force, torque


def measured(rec: Recording, sensor: Sensor) -> Recording:
    """The recording as ``sensor`` reports it: sign, offset (and drift), stamp offset."""
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) * 1e-9
    b_F, b_M = sensor.bias_at(t)
    sign = -1.0 if sensor.reaction else 1.0
    shift = int(round(sensor.stamp_offset * 1e9))
    return replace(
        rec,
        wrench_stamps=rec.wrench_stamps + shift,
        forces=sign * rec.forces + b_F,
        torques=sign * rec.torques + b_M,
    )


def quantise(rec: Recording, *, force_step: float, torque_step: float) -> Recording:
    """The recording with its wrench rounded to multiples of ``force_step`` [N] and
    ``torque_step`` [N m] (an ADC's resolution): ``F_q = step · round(F / step)``."""
    if not (force_step > 0 and torque_step > 0):
        raise ValueError(
            f'Expected force_step and torque_step > 0, got {force_step}, {torque_step}.'
        )
    return replace(
        rec,
        forces=force_step * np.round(rec.forces / force_step),
        torques=torque_step * np.round(rec.torques / torque_step),
    )
