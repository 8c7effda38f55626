"""External contacts on the body: a push, a collision, a hand (:class:`Contact`), added to a
recording's true wrench (:func:`with_contacts`); :func:`pushes` draws a few at random."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.sim.recording import Recording

__all__ = ['Contact', 'CONTACT_RAMP', 'contact_wrench_at', 'with_contacts', 'pushes']


#: Length [s] of each raised-cosine ramp of a contact (up and down; a quarter of the
#: contact's duration when that is shorter)
CONTACT_RAMP = 0.1


#: :func:`pushes` places its pushes between these fractions of the recording's duration
#: (none in the first 20 %: an estimator converges first; the end is quiet again)
_PUSHES_FROM, _PUSHES_TO = 0.2, 0.9


@dataclass(frozen=True)
class Contact:
    """An external wrench on the body for ``duration`` s from ``start`` s (from the first wrench
    sample): something pushing on it, a collision, a hand.

    ``force`` [N] and ``torque`` [N m, about A] are in the axes and the sign convention of the
    :class:`Recording`'s wrench (B axes for ``wrench_frame='body'``, W axes for ``'world'``;
    the wrench on the body): they are added to its forces and torques, before a sensor model
    (:func:`~fayet_ros.sim.sensor.measured`: a reaction sensor reports the contact negated).
    The profile (:meth:`profile`) ramps up and down as raised cosines and is full in between.
    """

    start: float
    duration: float
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.duration > 0:
            raise ValueError(f'Expected a contact duration > 0 s, got {self.duration}.')

    @property
    def ramp(self) -> float:
        """Length [s] of each ramp: :data:`CONTACT_RAMP`, or a quarter of the duration."""
        return min(CONTACT_RAMP, 0.25 * self.duration)

    def profile(self, t: ArrayLike) -> NDArray[np.float64]:
        """The contact's fraction (0 .. 1) at times ``t`` [s]: 0 outside [start, start +
        duration), ``(1 - cos(π τ / r)) / 2`` over the ramps (τ the time from the nearer end,
        r :attr:`ramp`), 1 in between; its integral is ``duration - ramp`` [s]."""
        tau = np.asarray(t, dtype=np.float64) - self.start
        r = self.ramp
        edge = np.minimum(tau, self.duration - tau)  # time from the nearer end
        s = np.where(edge < r, 0.5 * (1.0 - np.cos(np.pi * np.clip(edge, 0.0, r) / r)), 1.0)
        return np.where((tau >= 0.0) & (tau < self.duration), s, 0.0)


def contact_wrench_at(
    contacts: Sequence[Contact], t: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The summed wrench of ``contacts`` at times ``t`` [s from the first wrench sample]:
    ``(forces [N], torques [N m])``, (n, 3) each (what :func:`with_contacts` adds)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    force, torque = np.zeros((t.size, 3)), np.zeros((t.size, 3))
    for c in contacts:
        s = c.profile(t)[:, None]
        force += s * np.asarray(c.force, dtype=np.float64)
        torque += s * np.asarray(c.torque, dtype=np.float64)
    return force, torque


def with_contacts(rec: Recording, contacts: Sequence[Contact]) -> Recording:
    """The recording with the wrench of ``contacts`` added to its wrench samples, at their times
    from the first wrench stamp (as :func:`~fayet_ros.sim.sensor.measured` counts them); nothing
    else changes.

    The contact is part of the true wrench: apply this before
    :func:`~fayet_ros.sim.sensor.measured` (the sensor's sign, offset and stamp offset then act
    on it as on the rest).
    """
    t = (rec.wrench_stamps - rec.wrench_stamps[0]) * 1e-9
    force, torque = contact_wrench_at(contacts, t)
    return replace(rec, forces=rec.forces + force, torques=rec.torques + torque)


def pushes(
    duration: float,
    rng: np.random.Generator,
    n: int = 3,
    length: float = 1.5,
    low: float = 5.0,
    high: float = 15.0,
) -> tuple[Contact, ...]:
    """``n`` pushes of ``length`` s each on a recording of ``duration`` s: forces of a random
    magnitude in [low, high] N in random directions, no torque about A. The span from 20 % to
    90 % of the duration is cut into ``n`` equal slots, one push at a random place in each, so
    they never overlap and none comes in the first 20 % (an estimator converges first)."""
    if n < 1 or not length > 0 or not 0 <= low <= high:
        raise ValueError(
            f'Expected n >= 1, length > 0 and 0 <= low <= high, got {n}, {length}, {low}, {high}.'
        )
    slot = (_PUSHES_TO - _PUSHES_FROM) * duration / n
    if slot < length:
        raise ValueError(
            f'{n} pushes of {length} s do not fit in {_PUSHES_TO - _PUSHES_FROM:.0%} of a '
            f'{duration} s recording.'
        )
    starts = _PUSHES_FROM * duration + slot * np.arange(n) + rng.uniform(0.0, slot - length, n)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    forces = rng.uniform(low, high, size=(n, 1)) * directions
    return tuple(
        Contact(float(t0), float(length), (float(f[0]), float(f[1]), float(f[2])))
        for t0, f in zip(starts, forces, strict=True)
    )
