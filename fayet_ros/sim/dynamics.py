"""Newton–Euler dynamics of a rigid body, written apart from the Fayet form
(:mod:`fayet_ros.core.fayet`) so that each checks the other.

The wrench is F̃ (all external forces but gravity, applied to the body) and its moment M̃(A)
about A, in B axes. About A (``u = R^T (T_dd - gravity)``, ``I_A = I_G + m (|c|^2 E - c c^T)``)::

    F = m (u + alpha × c + omega × (omega × c))
    M = I_A alpha + omega × (I_A omega) + m c × u

:func:`inverse_dynamics` is the wrench of a prescribed motion; :func:`constant_force_motion`
integrates the motion under a constant world force at A (the paper's section 5).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.rotations import quaternion_to_matrix
from fayet_ros.sim.motions import MotionSamples

__all__ = ['inverse_dynamics', 'constant_force_motion']


def inverse_dynamics(
    body: InertialParameters,
    motion: MotionSamples,
    gravity: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Newton–Euler: ``(force, torque)`` about A in B axes that produce ``motion``, (n, 3) each."""
    g = np.asarray(gravity, dtype=np.float64)
    m, c = body.mass, body.com
    I_A = body.inertia_about_origin
    Rt = np.swapaxes(motion.R, 1, 2)
    u = (Rt @ (motion.T_dd - g)[..., None])[..., 0]
    w, al = motion.omega_b, motion.alpha_b
    force = m * (u + np.cross(al, c) + np.cross(w, np.cross(w, c)))
    Iw = w @ I_A.T
    torque = al @ I_A.T + np.cross(w, Iw) + m * np.cross(c, u)
    return force, torque


def _quat_multiply(q: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
    # Hamilton product, scalar-last (x, y, z, w)
    qv, qw = q[..., :3], q[..., 3:]
    rv, rw = r[..., :3], r[..., 3:]
    v = qw * rv + rw * qv + np.cross(qv, rv)
    w = qw * rw - np.sum(qv * rv, axis=-1, keepdims=True)
    return np.concatenate([v, w], axis=-1)


def constant_force_motion(
    body: InertialParameters,
    force_world: ArrayLike,
    t: ArrayLike,
    *,
    gravity: ArrayLike,
    rtol: float = 1e-12,
    atol: float = 1e-12,
) -> MotionSamples:
    """Forward dynamics of the paper's experiment: the body starts at rest with B = W, and a
    constant world force ``force_world`` acts at A (zero moment about A)."""
    t = np.asarray(t, dtype=np.float64)
    F_w = np.asarray(force_world, dtype=np.float64)
    g = np.asarray(gravity, dtype=np.float64)
    m, c = body.mass, body.com
    I_A = body.inertia_about_origin
    c_x = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    # [m E, -m c×; m c×, I_A] [u; alpha] = [F - m w×(w×c); M - w×(I_A w)]
    A = np.block([[m * np.eye(3), -m * c_x], [m * c_x, I_A]])

    def accelerations(q: NDArray, w: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        R = quaternion_to_matrix(q)
        F_b = R.T @ F_w
        rhs = np.concatenate([F_b - m * np.cross(w, np.cross(w, c)), -np.cross(w, I_A @ w)])
        sol = np.linalg.solve(A, rhs)
        u, alpha = sol[:3], sol[3:]
        return R @ u + g, alpha, R

    def rhs(_t: float, y: NDArray) -> NDArray:
        v, q, w = y[3:6], y[6:10], y[10:13]
        T_dd, alpha, _ = accelerations(q, w)
        q_d = 0.5 * _quat_multiply(q, np.concatenate([w, [0.0]]))  # q_d = 1/2 q ⊗ (w_b, 0)
        return np.concatenate([v, T_dd, q_d, alpha])

    y0 = np.zeros(13)
    y0[9] = 1.0
    sol = solve_ivp(rhs, (0.0, float(t[-1])), y0, method='DOP853', t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f'Forward dynamics failed: {sol.message}')
    Y = sol.y.T
    q = Y[:, 6:10] / np.linalg.norm(Y[:, 6:10], axis=1, keepdims=True)
    T_dd = np.empty((t.size, 3))
    alpha = np.empty((t.size, 3))
    R = np.empty((t.size, 3, 3))
    for i in range(t.size):
        T_dd[i], alpha[i], R[i] = accelerations(q[i], Y[i, 10:13])
    return MotionSamples(t, R, Y[:, 0:3], T_dd, Y[:, 10:13], alpha)
