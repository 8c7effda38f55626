"""The unknowns of the identification and their layout: the one module that knows them.

The unknowns form one general 4x4 matrix ``Z = H + K`` (docs/method.md (M5), (M33)):

- ``H = sym(Z)``, the Fayet matrix (symmetric 4x4, ten parameters; :mod:`fayet_ros.core.inertia`)
- ``K = skew(Z)``, the constant bias of the sensor as a wrench matrix
  ``[[b_M×, b_F], [-b_F^T, 0]]`` (antisymmetric 4x4, six parameters: force ``b_F`` [N] and
  torque ``b_M`` [N m] in the sensor's axes), present only when the layout has ``bias``

The space of 4x4 matrices is the orthogonal direct sum of the symmetric and antisymmetric
ones under the paper's scalar product ``<A, B> = tr(A B^T)``, so the paper's conjugate
gradients run unchanged in the subspace of the layout: the symmetric matrices (10
dimensions) or all 4x4 matrices (16). Everything that depends on how many unknowns there are
and what they are called (names, groups, vector coordinates, the basis of the normal
equations, the size of the uncertainty's score vectors, the small-sample factor) is here.

Vector coordinates ``x`` (n,): ``x[:10] = vech(H)``, the upper triangle of H row by row
(``K_xx K_xy K_xz m*c_x K_yy K_yz m*c_y K_zz m*c_z m``), then with bias ``x[10:16] =
(b_F, b_M)``. The basis matrices ``E_a`` satisfy ``Z = Σ_a x_a E_a`` for Z in the subspace.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['Layout', 'INERTIAL', 'WITH_BIAS', 'H_NAMES', 'BIAS_NAMES', 'vech', 'unvech']

#: Names of the entries of vech(H) (upper triangle of H, row by row).
H_NAMES = ('K_xx', 'K_xy', 'K_xz', 'm*c_x', 'K_yy', 'K_yz', 'm*c_y', 'K_zz', 'm*c_z', 'm')
#: Names of the bias coordinates: force then torque, in the sensor's axes.
BIAS_NAMES = ('b_Fx', 'b_Fy', 'b_Fz', 'b_Mx', 'b_My', 'b_Mz')

# The parts of H whose identification is judged on its own (uncertainty.py)
_H_GROUPS = {'mass': (9,), 'com': (3, 6, 8), 'inertia': (0, 1, 2, 4, 5, 7)}
_BIAS_GROUPS = {'bias_force': (10, 11, 12), 'bias_torque': (13, 14, 15)}

_IU = np.triu_indices(4)


def vech(H: ArrayLike) -> NDArray[np.float64]:
    """The ten independent entries of symmetric H, shape (..., 10): upper triangle, row-major."""
    H = np.asarray(H, dtype=np.float64)
    return H[..., _IU[0], _IU[1]]


def unvech(x: ArrayLike) -> NDArray[np.float64]:
    """Symmetric (..., 4, 4) matrices from their (..., 10) upper triangles."""
    x = np.asarray(x, dtype=np.float64)
    H = np.zeros(x.shape[:-1] + (4, 4))
    H[..., _IU[0], _IU[1]] = x
    H[..., _IU[1], _IU[0]] = x
    return H


def _bias_basis() -> NDArray[np.float64]:
    # E for b_F = e_k: [[0, e_k], [-e_k^T, 0]]; for b_M = e_k: [[e_k×, 0], [0, 0]]
    E = np.zeros((6, 4, 4))
    for k in range(3):
        E[k, k, 3], E[k, 3, k] = 1.0, -1.0
    E[3, 2, 1], E[3, 1, 2] = 1.0, -1.0  # e_x×
    E[4, 0, 2], E[4, 2, 0] = 1.0, -1.0  # e_y×
    E[5, 1, 0], E[5, 0, 1] = 1.0, -1.0  # e_z×
    return E


@dataclass(frozen=True)
class Layout:
    """Which unknowns are estimated: H always, the sensor bias when ``bias``."""

    bias: bool = False

    @property
    def n(self) -> int:
        """Number of unknowns (the dimension of the subspace): 10, or 16 with bias."""
        return 16 if self.bias else 10

    @property
    def names(self) -> tuple[str, ...]:
        return H_NAMES + (BIAS_NAMES if self.bias else ())

    @property
    def groups(self) -> dict[str, tuple[int, ...]]:
        """Coordinates of each physical part: mass, com, inertia (and bias_force/torque)."""
        return {**_H_GROUPS, **(_BIAS_GROUPS if self.bias else {})}

    @cached_property
    def basis(self) -> NDArray[np.float64]:
        """(n, 4, 4) matrices ``E_a`` with ``Z = Σ x_a E_a``."""
        E = unvech(np.eye(10))
        return np.concatenate([E, _bias_basis()]) if self.bias else E

    def project(self, Z: ArrayLike) -> NDArray[np.float64]:
        """Orthogonal projection (in ``<A, B> = tr(A B^T)``) of 4x4 matrices onto the
        subspace: the symmetric part, or Z itself when the bias is estimated (Sym ⊕ Skew is
        all of the 4x4 matrices)."""
        Z = np.asarray(Z, dtype=np.float64)
        if self.bias:
            return Z
        return 0.5 * (Z + np.swapaxes(Z, -1, -2))

    def pack(self, Z: ArrayLike) -> NDArray[np.float64]:
        """Coordinates x (n,) of Z (projected onto the subspace first)."""
        Z = np.asarray(Z, dtype=np.float64)
        H = 0.5 * (Z + np.swapaxes(Z, -1, -2))
        x = vech(H)
        if not self.bias:
            return x
        K = 0.5 * (Z - np.swapaxes(Z, -1, -2))
        b_F = K[..., :3, 3]
        b_M = np.stack([K[..., 2, 1], K[..., 0, 2], K[..., 1, 0]], axis=-1)
        return np.concatenate([x, b_F, b_M], axis=-1)

    def unpack(self, x: ArrayLike) -> NDArray[np.float64]:
        """Z (4, 4) from coordinates x (..., n)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1] != self.n:
            raise ValueError(f'Expected {self.n} coordinates, got shape {x.shape}.')
        return np.tensordot(x, self.basis, axes=1)

    @property
    def score_size(self) -> int:
        """Length of a block's score vector ``[vec N_T, vec N_F, b_T, b_F, bd_T, bd_F]``
        (uncertainty.py): the torque and force parts of its normal equations and of how b
        moves with a clock offset, ``2 n^2 + 4 n``."""
        return 2 * self.n * self.n + 4 * self.n

    @property
    def min_blocks(self) -> int:
        """Fewest blocks of data a covariance is computed from (``k > n + 1``, so that the
        small-sample factor ``k / (k - n)`` is at most ``(n + 2) / 2``)."""
        return self.n + 2

    def small_sample_factor(self, blocks: int) -> float:
        """``k / (k - n)`` (as HC1 does for residuals: k blocks, n parameters)."""
        return blocks / (blocks - self.n)


#: The ten inertial parameters alone (the paper's problem).
INERTIAL = Layout(bias=False)
#: The ten inertial parameters and the six of the sensor bias.
WITH_BIAS = Layout(bias=True)
