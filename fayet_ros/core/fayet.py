"""The Fayet form of the equations of motion of a rigid body (the paper's section 2).

Symbols (a leading ``n`` axis means one matrix per sample; SI units):

- ``R``        (n, 3, 3) rotation of the body frame B to the world frame W
- ``R_dd``     (n, 3, 3) second time derivative of R [1/s^2]
- ``T_dd``     (n, 3)    acceleration of the reference point A in W [m/s^2]
- ``gravity``  (3,)      gravitational acceleration in W (default ``[0, 0, -9.81]``); the
               paper's ``g`` is ``-gravity``
- ``force``    (n, 3)    resultant F̃ of the external forces except gravity [N]
- ``torque``   (n, 3)    their moment M̃(A) about A [N m]
- ``Omega``    (n, 4, 4) ``[[R, 0], [0, 1]]``
- ``Theta``    (n, 4, 4) ``[[R_dd, T_dd - gravity], [0, 0]]``
- ``Gamma``    (n, 4, 4) ``[[M̃×, F̃], [-F̃^T, 0]]``, ``M̃×`` the matrix with ``M̃× v = M̃ × v``
- ``Psi``      (n, 4, 4) body-form kinematics ``Omega^T Theta = [[R^T R_dd, R^T (T_dd - gravity)],
               [0, 0]]``
- ``H``        (4, 4)    Fayet global inertia (see :mod:`fayet_ros.core.inertia`)

World form, the paper's (2.2), docs/method.md (M10):
``Theta H Omega^T - Omega H Theta^T = Gamma_W``. Multiplying by ``Omega^T`` on the left and
``Omega`` on the right gives the body form used by the estimator (M11),
``Psi H - H Psi^T = Gamma_B`` with ``Gamma_B = Omega^T Gamma_W Omega`` (the wrench in B axes).
Both sides are antisymmetric: six scalar equations per sample, linear in H and, for fixed H,
linear in Psi — which is why the same linear filter may be applied to Psi and
Gamma without changing the equation (docs/method.md §5.3).

Numpy only: this module is part of the ROS-free core.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.layout import INERTIAL, Layout

__all__ = [
    'DEFAULT_GRAVITY',
    'skew',
    'unskew',
    'omega',
    'theta',
    'gamma',
    'psi',
    'gamma_body',
    'fayet_world',
    'fayet_body',
    'wrench_from_gamma',
    'regressor',
]

DEFAULT_GRAVITY = np.array([0.0, 0.0, -9.81])


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Antisymmetric matrices ``v×`` of vectors ``v`` with shape (..., 3)."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def unskew(S: ArrayLike) -> NDArray[np.float64]:
    """Vector of the antisymmetric part of matrices S with shape (..., 3, 3)."""
    S = np.asarray(S, dtype=np.float64)
    return 0.5 * np.stack(
        [S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0], S[..., 1, 0] - S[..., 0, 1]],
        axis=-1,
    )


def omega(R: ArrayLike) -> NDArray[np.float64]:
    """``Omega = [[R, 0], [0, 1]]`` (seed, section 2)."""
    R = np.asarray(R, dtype=np.float64)
    out = np.zeros(R.shape[:-2] + (4, 4))
    out[..., :3, :3] = R
    out[..., 3, 3] = 1.0
    return out


def theta(
    R_dd: ArrayLike, T_dd: ArrayLike, gravity: ArrayLike = DEFAULT_GRAVITY
) -> NDArray[np.float64]:
    """``Theta = [[R_dd, T_dd - gravity], [0, 0]]`` (seed, section 2, with g = -gravity)."""
    R_dd = np.asarray(R_dd, dtype=np.float64)
    out = np.zeros(R_dd.shape[:-2] + (4, 4))
    out[..., :3, :3] = R_dd
    out[..., :3, 3] = np.asarray(T_dd, dtype=np.float64) - np.asarray(gravity, dtype=np.float64)
    return out


def gamma(torque: ArrayLike, force: ArrayLike) -> NDArray[np.float64]:
    """``Gamma = [[M×, F], [-F^T, 0]]`` (seed, section 2)."""
    force = np.asarray(force, dtype=np.float64)
    out = np.zeros(force.shape[:-1] + (4, 4))
    out[..., :3, :3] = skew(torque)
    out[..., :3, 3] = force
    out[..., 3, :3] = -force
    return out


def psi(
    R: ArrayLike, R_dd: ArrayLike, T_dd: ArrayLike, gravity: ArrayLike = DEFAULT_GRAVITY
) -> NDArray[np.float64]:
    """Body form ``Psi = Omega^T Theta = [[R^T R_dd, R^T (T_dd - gravity)], [0, 0]]``."""
    R = np.asarray(R, dtype=np.float64)
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros(R.shape[:-2] + (4, 4))
    out[..., :3, :3] = Rt @ np.asarray(R_dd, dtype=np.float64)
    a = np.asarray(T_dd, dtype=np.float64) - np.asarray(gravity, dtype=np.float64)
    out[..., :3, 3] = (Rt @ a[..., None])[..., 0]
    return out


def gamma_body(
    torque: ArrayLike, force: ArrayLike, R: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``Gamma_B``: the wrench in B axes; with ``R`` given, ``torque, force`` are in W axes.

    ``Omega^T Gamma_W Omega = [[(R^T M)×, R^T F], [-(R^T F)^T, 0]]``.
    """
    torque = np.asarray(torque, dtype=np.float64)
    force = np.asarray(force, dtype=np.float64)
    if R is not None:
        Rt = np.swapaxes(np.asarray(R, dtype=np.float64), -1, -2)
        torque = (Rt @ torque[..., None])[..., 0]
        force = (Rt @ force[..., None])[..., 0]
    return gamma(torque, force)


def fayet_world(H: ArrayLike, Omega: ArrayLike, Theta: ArrayLike) -> NDArray[np.float64]:
    """Left side of the paper's (2.2): ``Theta H Omega^T - Omega H Theta^T``."""
    H = np.asarray(H, dtype=np.float64)
    A = np.asarray(Theta) @ H @ np.swapaxes(np.asarray(Omega), -1, -2)
    return A - np.swapaxes(A, -1, -2)


def fayet_body(H: ArrayLike, Psi: ArrayLike) -> NDArray[np.float64]:
    """Left side of the body form: ``Psi H - H Psi^T``."""
    Psi, H = np.asarray(Psi, dtype=np.float64), np.asarray(H, dtype=np.float64)
    if H.shape == (4, 4) and Psi.ndim == 3 and Psi.shape[1:] == (4, 4):
        # one H for a stack: one (4n, 4) x (4, 4) product instead of n small ones
        A = (np.ascontiguousarray(Psi).reshape(-1, 4) @ H).reshape(Psi.shape)
    else:
        A = Psi @ H
    return A - np.swapaxes(A, -1, -2)


def wrench_from_gamma(Gamma: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(torque, force)`` of antisymmetric matrices ``[[M×, F], [-F^T, 0]]``."""
    Gamma = np.asarray(Gamma, dtype=np.float64)
    return unskew(Gamma[..., :3, :3]), 0.5 * (Gamma[..., :3, 3] - Gamma[..., 3, :3])


def regressor(Psi: ArrayLike, layout: Layout = INERTIAL) -> NDArray[np.float64]:
    """Linear map from the layout's coordinates x to the model wrench ``[M; F]`` of
    ``Psi H - H Psi^T + K`` (:mod:`fayet_ros.core.layout`), shape (n_samples, 6, n).

    ``Y @ vech(H) = concat(wrench_from_gamma(fayet_body(H, Psi)))`` for the ten inertial
    parameters. A test oracle (a direct least-squares solve); the estimator itself works in
    the paper's matrix form.
    """
    Psi = np.asarray(Psi, dtype=np.float64)
    E = layout.basis  # (n, 4, 4)
    H, K = 0.5 * (E + np.swapaxes(E, 1, 2)), 0.5 * (E - np.swapaxes(E, 1, 2))
    cols = fayet_body(H[:, None], Psi[None]) + K[:, None]  # (n, samples, 4, 4)
    torque, force = wrench_from_gamma(cols)
    return np.moveaxis(np.concatenate([torque, force], axis=-1), 0, -1)
