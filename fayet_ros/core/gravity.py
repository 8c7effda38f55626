"""Gravity's direction as the data show it, to name a gravity set wrong (docs/method.md §3.16).

:class:`ForceMean`: the mean of the measured force turned into W,
``mean(R F) = m (Δv_G / T - gravity) + mean(R) b`` (Newton for the COM G; b the sensor's
offset in B), points against gravity for a recording between two rests with a zeroed sensor.
Gravity enters every sample (``Psi = [[R^T R_dd, R^T (T_dd - gravity)], [0, 0]]``): Psi is
affine in it, so the sums of another gravity are exact polynomials of the recorded ones, but
only with ~200 more running sums carried through every stage; a candidate direction is
therefore tested on the samples made again (the adapters'), and a misfit that no other cause
explains names gravity as a suspect when the measured direction is more than
``SUSPECT_ANGLE`` from the one set (:func:`gravity_candidates`: the axes of W and the
measured direction, nearest the measured one first).

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.rotations import quaternion_to_matrix

__all__ = ['ForceMean', 'SUSPECT_ANGLE', 'earth_gravity', 'format_vector', 'gravity_candidates']

# |g| outside this is not the Earth's [m/s^2]
_EARTH = (9.7, 9.9)

#: A misfit names gravity as a suspect when the measured direction is this far from the one
#: set [deg] (a correct one: within a few degrees, the sensor's offset and the motion aside)
SUSPECT_ANGLE = 60.0
# A measured direction this near an axis of W [deg] is that axis (what a user types)
_AXIS = 2.0
# Candidates this far from the measured line [deg] are not tried: they cannot fit
_CANDIDATE = 60.0
# A force above this [N] is no reading of a sensor (a flipped exponent)
_MAX_FORCE = 1e6
# A wrench is turned by the pose nearest its stamp when one lies this near [ns]
_MATCH_NS = 50_000_000


class ForceMean:
    """The mean measured force in W (module docstring): at each pose, the force of the finite
    wrench nearest its stamp (none within 50 ms: left out) turned by the pose's rotation,
    or taken as it is when it is in world axes. Chunks in any order; memory O(1)."""

    def __init__(self) -> None:
        self._sum = np.zeros(3)  # Σ R F over the poses counted [N], recorded sign
        self.count = 0

    def add(
        self,
        pose_stamps: NDArray[np.int64],
        poses: NDArray[np.float64],
        wrench_stamps: NDArray[np.int64],
        wrenches: NDArray[np.float64],
        *,
        world: bool,
    ) -> None:
        """Poses (n,) int ns and (n, 7) positions and quaternions x, y, z, w; wrenches (m,)
        int ns and (m, 6) forces and torques, in B axes (``world``: in W axes)."""
        forces = wrenches[:, :3]
        # finite and of a size a sensor measures (a flipped exponent is no force; the spike
        # gate drops it from the samples, and here it would swamp the mean)
        ok = np.all(np.abs(forces) < _MAX_FORCE, axis=1)
        forces, ws = forces[ok], wrench_stamps[ok]
        if world:
            self._sum += forces.sum(axis=0)
            self.count += int(forces.shape[0])
            return
        q = poses[:, 3:7]
        norms = np.linalg.norm(q, axis=1)
        good = np.all(np.isfinite(q), axis=1) & (norms > 0.5) & (norms < 1.5)
        ps, q = pose_stamps[good], q[good]
        if not (ps.size and ws.size):
            return
        if np.any(np.diff(ws) < 0):
            order = np.argsort(ws, kind='stable')
            ws, forces = ws[order], forces[order]
        # the nearer of the wrenches on either side of each pose (one per pose: the pose
        # rate is plenty for a mean, and one rotation per pose)
        hi = np.clip(np.searchsorted(ws, ps), 0, ws.size - 1)
        lo = np.maximum(hi - 1, 0)
        near = np.where(np.abs(ws[lo] - ps) < np.abs(ws[hi] - ps), lo, hi)
        close = np.abs(ws[near] - ps) <= _MATCH_NS
        if not np.any(close):
            return
        R = quaternion_to_matrix(q[close])
        self._sum += np.einsum('nij,nj->i', R, forces[near[close]])  # Σ R F
        self.count += int(np.count_nonzero(close))

    def gravity(self, magnitude: float, sign: float) -> NDArray[np.float64] | None:
        """The gravity [m/s^2] of ``magnitude`` that the mean force points against, for the
        wrench taken with ``sign`` (+1: what acts on the body, -1: the reaction); None
        before any wrench was counted, for a magnitude or a mean force of zero."""
        if self.count == 0 or not magnitude > 0:
            return None
        mean = sign * self._sum / self.count
        norm = float(np.linalg.norm(mean))
        if not (norm > 0 and math.isfinite(norm)):
            return None
        return -magnitude * mean / norm


def _angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """The angle [deg] between two vectors (not zero)."""
    c = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return math.degrees(math.acos(min(max(c, -1.0), 1.0)))


def earth_gravity(gravity: NDArray[np.float64] | tuple[float, ...]) -> bool:
    """Whether a gravity vector [m/s^2] has the Earth's magnitude."""
    return _EARTH[0] <= float(np.linalg.norm(gravity)) <= _EARTH[1]


def gravity_candidates(
    gravity: NDArray[np.float64] | tuple[float, ...], measured: NDArray[np.float64] | None
) -> list[NDArray[np.float64]]:
    """The gravities to try when the one set does not fit (module docstring): ±x, ±y, ±z of
    W at its magnitude and, unless within 2 deg of one of them, the measured direction and
    its opposite (the wrench's sign may have been decided under the wrong gravity), the one
    set left out. With a measured direction: those within 60 deg of its line, the nearest
    first; without: the opposite of the set first."""
    g = np.asarray(gravity, dtype=np.float64)
    size = float(np.linalg.norm(g))
    axes = [sign * size * e for e in np.eye(3) for sign in (1.0, -1.0)]
    found = list(axes)
    if measured is not None:
        found += [v for v in (measured, -measured) if all(_angle(v, a) > _AXIS for a in axes)]
    found = [c for c in found if _angle(c, g) > _AXIS]
    if measured is None:
        return sorted(found, key=lambda c: float(c @ g))
    cos = [float(c @ measured) / (size * float(np.linalg.norm(measured))) for c in found]
    ranked = sorted(zip(cos, found, strict=True), key=lambda cv: (-abs(cv[0]), -cv[0]))
    limit = math.cos(math.radians(_CANDIDATE))
    return [c for k, c in ranked if abs(k) >= limit]


def format_vector(v: NDArray[np.float64] | tuple[float, ...]) -> str:
    """A vector as a user types it after ``--gravity`` (``0 0 -9.81``)."""
    return ' '.join(f'{float(x) + 0.0:.4g}' for x in v)


def _gravity_suspect(
    head: str,
    gravity: NDArray[np.float64],
    measured: NDArray[np.float64] | None,
    *,
    auto_sign: bool,
    reversed_: bool,
) -> str | None:
    """A misfit's line naming gravity from the mean force alone (module docstring). The sums
    took the wrench with some sign and the gravity set, and they do not fit. If the mean force
    under that sign points more than ``SUSPECT_ANGLE`` away from the gravity set, the
    gravities it points against are named, with the sign as set and, when ``auto_sign`` chose
    it (it chooses wrongly under a wrong gravity), reversed. If it agrees only because
    ``auto_sign`` reversed the wrench, the other reading (the sign as set, the gravity it
    says) is named as a condition: a sensor that reports the reaction looks the same."""
    if measured is None or not earth_gravity(gravity):
        return None
    used = -measured if reversed_ else measured  # under the sums' sign
    if _angle(used, gravity) > SUSPECT_ANGLE:
        options = [_nearest_axis(measured)] + ([_nearest_axis(-measured)] if auto_sign else [])
        options = [g for g in options if _angle(g, gravity) > _AXIS]
        if not options:
            return None
        other = (
            f' ({format_vector(options[1])} if the sensor reports the other sign)'
            if len(options) > 1
            else ''
        )
        return (
            f'{head}; gravity: the mean measured force points {_angle(used, gravity):.0f} deg '
            f'away from the {format_vector(gravity)} set, as gravity '
            f'{format_vector(options[0])} would{other}: check --gravity (node: gravity), in '
            'the base frame (fayet_identify tries the candidates on a recording)'
        )
    if reversed_ and _angle(measured, gravity) > SUSPECT_ANGLE:
        return (
            f"{head}; gravity: the wrench's sign was found reversed and the fit still fails: "
            'if the sensor reports the load on the body (the sign as set), the mean measured '
            f'force says gravity {format_vector(_nearest_axis(measured))}, not the '
            f'{format_vector(gravity)} set: check --gravity (node: gravity)'
        )
    return None


def _nearest_axis(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """The axis of W nearest g (within 10 deg) at its magnitude, else g itself."""
    size = float(np.linalg.norm(g))
    axis = min(
        (sign * size * e for e in np.eye(3) for sign in (1.0, -1.0)),
        key=lambda a: _angle(a, g),
    )
    return axis if _angle(axis, g) <= 10.0 else g
