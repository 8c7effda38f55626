"""The estimate as shapes to look at (RViz markers), without ROS: the node turns each
:class:`Shape` into a visualization_msgs/Marker of ``~/markers``.

Symbols (SI units, B axes, from B's origin; the published estimate's frame):

- ``COM``: a sphere of ``COM_DIAMETER`` at the centre of mass c
- the equivalent uniform box: the box of the estimate's mass m whose principal moments are
  the estimate's, ``I_1..3`` (eigenvalues of I_G, eigenvectors ``V``, ``det V = +1``), its
  edges along V (``a_i^2 = 6 (I_j + I_k - I_i) / m``, {i, j, k} = {1, 2, 3}), centred at c;
  moments that no box has (``I_j + I_k < I_i``: the triangle inequality broken) give that
  edge 0 (drawn at ``MIN_EDGE``) and ``boxable`` false
- the COM's ±2σ ellipsoid: semi-axes ``2 sqrt(λ_i)`` along the eigenvectors of the COM's
  covariance (delta method from the estimate's covariance), centred at c
- colour by what is identified: green when that part (``com`` for the sphere and the
  ellipsoid, ``inertia`` for the box) is, orange when it is not
- namespaces and ids (:data:`NAMESPACES`): one Marker per concept, id 0 each; a shape that
  cannot be drawn (no estimate, no covariance yet) comes with ``visible`` false (DELETE)

Numpy only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.layout import Layout
from fayet_ros.core.rotations import matrix_to_quaternion
from fayet_ros.core.uncertainty import Uncertainty

__all__ = [
    'NAMESPACES',
    'COM_DIAMETER',
    'MIN_EDGE',
    'Shape',
    'box_edges',
    'com_jacobian',
    'shapes',
    'estimate_shapes',
]

#: (namespace, id) of each concept, stable across estimates
NAMESPACES = {'com': ('com', 0), 'box': ('inertia_box', 0), 'ellipsoid': ('com_2sigma', 0)}
COM_DIAMETER = 0.02
MIN_EDGE = 1e-3
IDENTIFIED = (0.2, 0.8, 0.2)
NOT_IDENTIFIED = (1.0, 0.55, 0.0)


@dataclass(frozen=True, eq=False)
class Shape:
    """One marker: ``ns``, ``id``; ``kind`` 'sphere' or 'cube'; pose ``position`` (3,) and
    ``orientation`` (x, y, z, w); ``scale`` (3,) full extents [m]; ``color`` (r, g, b, a);
    ``visible`` (False: delete it)."""

    ns: str
    id: int
    kind: str
    position: NDArray[np.float64]
    orientation: NDArray[np.float64]
    scale: NDArray[np.float64]
    color: tuple[float, float, float, float]
    visible: bool = True


def _frame(M: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Eigenvalues (ascending) and a right-handed frame of eigenvectors of a symmetric M."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    if np.linalg.det(V) < 0:
        V[:, 2] = -V[:, 2]
    return w, V


def box_edges(mass: float, moments: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    """Edges (3,) [m] of the uniform box of ``mass`` with principal ``moments`` (3,) (module
    docstring), and whether such a box exists."""
    m_i = np.asarray(moments, dtype=np.float64)
    sq = 6.0 * (m_i.sum() - 2.0 * m_i) / mass  # a_i^2 = 6 (I_j + I_k - I_i) / m
    boxable = bool(np.all(sq >= 0))
    return np.sqrt(np.maximum(sq, 0.0)), boxable


def _color(identified: Mapping[str, bool] | None, part: str, alpha: float) -> tuple:
    rgb = IDENTIFIED if identified is not None and identified.get(part, False) else NOT_IDENTIFIED
    return (*rgb, alpha)


def _hidden(key: str, kind: str) -> Shape:
    ns, i = NAMESPACES[key]
    zero = np.zeros(3)
    return Shape(ns, i, kind, zero, np.array([0.0, 0, 0, 1]), zero, (0.0, 0, 0, 0), False)


def shapes(
    parameters: InertialParameters | None,
    *,
    com_covariance: NDArray[np.float64] | None = None,
    identified: Mapping[str, bool] | None = None,
) -> list[Shape]:
    """The three shapes of an estimate (module docstring), in the order of
    :data:`NAMESPACES`; all hidden when there is no estimate (m <= 0)."""
    if parameters is None or not parameters.mass > 0 or not np.all(np.isfinite(parameters.com)):
        return [_hidden('com', 'sphere'), _hidden('box', 'cube'), _hidden('ellipsoid', 'sphere')]
    c = np.asarray(parameters.com, dtype=np.float64)
    out = [
        Shape(
            *NAMESPACES['com'],
            'sphere',
            c,
            np.array([0.0, 0, 0, 1]),
            np.full(3, COM_DIAMETER),
            _color(identified, 'com', 1.0),
        ),  # fmt: skip
    ]
    moments, V = _frame(parameters.inertia)
    if np.all(np.isfinite(moments)):
        edges, _ = box_edges(parameters.mass, moments)
        out.append(
            Shape(
                *NAMESPACES['box'],
                'cube',
                c,
                matrix_to_quaternion(V),
                np.maximum(edges, MIN_EDGE),
                _color(identified, 'inertia', 0.4),
            )  # fmt: skip
        )
    else:
        out.append(_hidden('box', 'cube'))
    if com_covariance is not None and np.all(np.isfinite(com_covariance)):
        lam, U = _frame(np.asarray(com_covariance, dtype=np.float64))
        diameters = 4.0 * np.sqrt(np.maximum(lam, 0.0))  # ±2σ
        out.append(
            Shape(
                *NAMESPACES['ellipsoid'],
                'sphere',
                c,
                matrix_to_quaternion(U),
                np.maximum(diameters, MIN_EDGE),
                _color(identified, 'com', 0.35),
            )  # fmt: skip
        )
    else:
        out.append(_hidden('ellipsoid', 'sphere'))
    return out


# where h (H[0:3, 3]) and m (H[3, 3]) are among the ten coordinates of H (upper triangle)
_H_INDEX = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(*np.triu_indices(4), strict=True))}
_H_COLUMN = [_H_INDEX[(i, 3)] for i in range(3)]
_MASS = _H_INDEX[(3, 3)]


def com_jacobian(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``d c / d x`` (3, n) at coordinates x (n,) of a layout, exactly: ``c = h / m`` with
    ``h = H[0:3, 3]``, ``m = H[3, 3]`` of H's ten coordinates ``x[:10]``."""
    m = float(x[_MASS])
    c = x[_H_COLUMN] / m
    J = np.zeros((3, x.shape[0]))
    J[np.arange(3), _H_COLUMN] = 1.0 / m
    J[:, _MASS] = -c / m
    return J


def estimate_shapes(
    parameters: InertialParameters | None,
    uncertainty: Uncertainty | None,
    Z: NDArray[np.float64],
) -> list[Shape]:
    """:func:`shapes` of a pipeline estimate: the COM's covariance from the estimate's
    covariance ``uncertainty.cov`` by the delta method at Z, what is identified from
    ``uncertainty.identified``."""
    cov_c = None
    identified = None
    if uncertainty is not None:
        identified = uncertainty.identified
        if uncertainty.known and parameters is not None and parameters.mass > 0:
            layout = Layout(bias=uncertainty.cov.shape[0] == 16)
            J = com_jacobian(layout.pack(Z))
            cov_c = J @ uncertainty.cov @ J.T
    return shapes(parameters, com_covariance=cov_c, identified=identified)
