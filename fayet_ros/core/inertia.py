"""Inertia parameters of a rigid body and the Fayet global inertia (pseudo-inertia) matrix.

Symbols (all in the body frame B, SI units):

- ``m``      mass [kg]
- ``c``      centre of mass relative to the reference point A (origin of B), shape (3,) [m]
- ``I_G``    inertia tensor about the centre of mass, B axes, shape (3, 3) [kg m^2];
             tensor convention of URDF/SDF and ``geometry_msgs/Inertia``: ``ixy = -∫ x y dm``
- ``I_A``    inertia tensor about A, ``I_A = I_G + m (|c|^2 E - c c^T)`` (Huygens–Steiner)
- ``K0``     Poinsot tensor about A, ``K0 = ∫ r r^T dm = tr(I_A)/2 E - I_A``
             (seed, remark 2 of section 1)
- ``H``      Fayet global inertia, shape (4, 4): ``H = [[K0, m c], [m c^T, m]]``
             (seed, section 2); ``H = ∫ [r; 1][r; 1]^T dm`` is positive definite for every
             real body, and H is additive: the H of a composite body is the sum of its parts'.

Numpy only: this module is part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    'InertialParameters',
    'Consistency',
    'box',
    'cylinder',
    'composite',
    'check_consistency',
    'poinsot_from_inertia',
    'inertia_from_poinsot',
    'pseudo_inertia',
    'from_pseudo_inertia',
]

_E3 = np.eye(3)


def _vector3(value: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f'Expected `{name}` to have shape (3,), got {arr.shape}.')
    return arr


def _matrix(value: ArrayLike, name: str, n: int) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (n, n):
        raise ValueError(f'Expected `{name}` to have shape ({n}, {n}), got {arr.shape}.')
    return arr


def poinsot_from_inertia(I_A: ArrayLike) -> NDArray[np.float64]:
    """Poinsot tensor ``K0 = tr(I_A)/2 E - I_A`` from the inertia tensor about the same point."""
    I_A = _matrix(I_A, 'I_A', 3)
    return np.trace(I_A) / 2.0 * _E3 - I_A


def inertia_from_poinsot(K0: ArrayLike) -> NDArray[np.float64]:
    """Inertia tensor ``I(A) = tr(K0) E - K0`` (seed, section 5)."""
    K0 = _matrix(K0, 'K0', 3)
    return np.trace(K0) * _E3 - K0


def _steiner(m: float, c: NDArray[np.float64]) -> NDArray[np.float64]:
    # m (|c|^2 E - c c^T): inertia of a point mass m at c about the origin
    return m * (float(c @ c) * _E3 - np.outer(c, c))


@dataclass(frozen=True)
class InertialParameters:
    """The ten inertia parameters: mass, centre of mass (B, from A), inertia about the COM."""

    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, 'mass', float(self.mass))
        object.__setattr__(self, 'com', _vector3(self.com, 'com'))
        inertia = _matrix(self.inertia, 'inertia', 3)
        object.__setattr__(self, 'inertia', 0.5 * (inertia + inertia.T))

    @classmethod
    def from_pseudo_inertia(cls, H: ArrayLike) -> InertialParameters:
        """Parameters from the Fayet matrix H; requires ``H[3, 3] = m != 0``."""
        H = _matrix(H, 'H', 4)
        m = float(H[3, 3])
        if m == 0.0 or not np.isfinite(m):
            raise ValueError(f'Expected H[3, 3] (the mass) to be finite and non-zero, got {m}.')
        c = H[:3, 3] / m
        I_A = inertia_from_poinsot(0.5 * (H[:3, :3] + H[:3, :3].T))
        return cls(m, c, I_A - _steiner(m, c))

    @property
    def inertia_about_origin(self) -> NDArray[np.float64]:
        """Inertia tensor about A (the origin of B): ``I_A = I_G + m (|c|^2 E - c c^T)``."""
        return self.inertia + _steiner(self.mass, self.com)

    @property
    def pseudo_inertia(self) -> NDArray[np.float64]:
        """Fayet global inertia ``H = [[K0, m c], [m c^T, m]]``."""
        H = np.empty((4, 4))
        H[:3, :3] = poinsot_from_inertia(self.inertia_about_origin)
        H[:3, 3] = H[3, :3] = self.mass * self.com
        H[3, 3] = self.mass
        return H

    @property
    def principal_moments(self) -> NDArray[np.float64]:
        """Eigenvalues of the inertia about the COM, ascending [kg m^2]."""
        return np.linalg.eigvalsh(self.inertia).astype(np.float64)

    def transformed(self, rotation: ArrayLike, translation: ArrayLike) -> InertialParameters:
        """The same body expressed in a frame B' where ``x_B' = rotation @ x_B + translation``."""
        R = _matrix(rotation, 'rotation', 3)
        p = _vector3(translation, 'translation')
        return InertialParameters(self.mass, R @ self.com + p, R @ self.inertia @ R.T)


def pseudo_inertia(mass: float, com: ArrayLike, inertia: ArrayLike) -> NDArray[np.float64]:
    """H from (m, c, I_G); see :class:`InertialParameters`."""
    return InertialParameters(
        mass, _vector3(com, 'com'), _matrix(inertia, 'inertia', 3)
    ).pseudo_inertia


def from_pseudo_inertia(H: ArrayLike) -> InertialParameters:
    """(m, c, I_G) from H; see :meth:`InertialParameters.from_pseudo_inertia`."""
    return InertialParameters.from_pseudo_inertia(H)


def box(
    mass: float,
    size: ArrayLike,
    *,
    center: ArrayLike = (0.0, 0.0, 0.0),
    rotation: ArrayLike | None = None,
) -> InertialParameters:
    """Homogeneous box with edges ``size`` along its own axes, centred at ``center`` in B.

    ``rotation`` maps the box's axes to B (default: aligned).
    """
    a, b, c = _vector3(size, 'size')
    I_box = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    body = InertialParameters(mass, np.zeros(3), I_box)
    return body.transformed(np.eye(3) if rotation is None else rotation, center)


def cylinder(
    mass: float,
    radius: float,
    length: float,
    *,
    center: ArrayLike = (0.0, 0.0, 0.0),
    rotation: ArrayLike | None = None,
) -> InertialParameters:
    """Homogeneous solid cylinder with its axis along its own z, centred at ``center`` in B."""
    i_xx = mass * (3.0 * radius**2 + length**2) / 12.0
    I_cyl = np.diag([i_xx, i_xx, mass * radius**2 / 2.0])
    body = InertialParameters(mass, np.zeros(3), I_cyl)
    return body.transformed(np.eye(3) if rotation is None else rotation, center)


def composite(*parts: InertialParameters) -> InertialParameters:
    """Rigid assembly of parts given in the same frame B: the Fayet matrices add."""
    if not parts:
        raise ValueError('Expected at least one part, got none.')
    return InertialParameters.from_pseudo_inertia(sum(p.pseudo_inertia for p in parts))


@dataclass(frozen=True)
class Consistency:
    """Physical-consistency report of a Fayet matrix H.

    ``positive_definite``: H ≻ 0 (m > 0 and a real mass distribution can exist).
    ``triangle``: the principal moments of I_G satisfy ``I1 + I2 >= I3`` (and permutations).
    ``min_eigenvalue``: smallest eigenvalue of H, relative to its largest.
    """

    positive_definite: bool
    triangle: bool
    min_eigenvalue: float

    @property
    def consistent(self) -> bool:
        return self.positive_definite and self.triangle


def check_consistency(H: ArrayLike, *, rtol: float = 1e-12) -> Consistency:
    """Check H ≻ 0 and the triangle inequality of the central principal moments."""
    H = _matrix(H, 'H', 4)
    if not np.all(np.isfinite(H)):
        return Consistency(False, False, float('nan'))
    eig = np.linalg.eigvalsh(0.5 * (H + H.T))
    rel_min = float(eig[0] / max(abs(eig[-1]), np.finfo(float).tiny))
    positive = bool(rel_min > rtol)
    triangle = False
    if H[3, 3] > 0:
        moments = InertialParameters.from_pseudo_inertia(H).principal_moments
        scale = max(float(np.abs(moments).max()), np.finfo(float).tiny)
        triangle = bool(
            moments[0] >= -rtol * scale and moments[0] + moments[1] >= moments[2] - rtol * scale
        )
    return Consistency(positive, triangle, rel_min)
