"""The body's motion along a kinematic chain: pose, velocities and accelerations of the body
frame B in the base frame W from the joints' positions, velocities and accelerations.

Symbols (SI units; W fixed; every vector in W axes unless it says B):

- chain (:class:`fayet_ros.robot.model.Chain`): the moving joints from W to B in the order met
  going from W to B: first the ``up`` joints (crossed from child to parent, sign ``σ = -1``),
  then the ``down`` joints (``σ = +1``); a mimic joint moves as ``multiplier × leader``
- joint j: frame ``F_j`` (its parent link's frame times its URDF origin), axis ``z_j`` and
  origin ``p_j`` of ``F_j`` in W at the current configuration
- twist of joint j (Featherstone's spatial vectors, about W's origin):
  ``S_j = σ (z_j, p_j × z_j)`` (revolute), ``σ (0, z_j)`` (prismatic)
- velocity and acceleration of B relative to W, summed along the chain::

      V = Σ_j S_j qd_j,     A = Σ_j S_j qdd_j + (V_<j ×̂ S_j) qd_j

  with ``V_<j`` the sum over the joints before j and the cross product of twists
  ``(ω, v) ×̂ (z, u) = (ω × z, ω × u + v × z)``
- of B's origin T: ``Ṫ = v + ω × T``, ``T̈ = a + α × T + ω × Ṫ`` where ``V = (ω, v)`` and
  ``A = (α, a)``; in B axes ``ω_B = R^T ω``, ``α_B = R^T α`` (R = R_W_B)
- with the joints' jerks ``qddd``, the time derivative of A (``Ṡ_j = V_<j ×̂ S_j``)::

      Ȧ = Σ_j S_j qddd_j + 2 Ṡ_j qdd_j + (A_<j ×̂ S_j + V_<j ×̂ Ṡ_j) qd_j = (α̇, ȧ)

  and ``T⃛ = ȧ + α̇ × T + 2 α × Ṫ + ω × T̈``, ``α̇_B = R^T α̇ - ω_B × α_B``
- ``jacobian`` (n, 6, k): ``(ω, Ṫ) = jacobian · qd`` over the chain's k actuated joints

Numpy only (part of the ROS-free core); :mod:`fayet_ros.sim.arm` computes the same
quantities for the UR5e by a separate Denavit–Hartenberg recursion (the tests compare them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.robot.model import Chain, Joint, RobotError

__all__ = ['BodyMotion', 'body_motion', 'position_jacobian']


@dataclass(frozen=True, eq=False)
class BodyMotion:
    """B in W at n samples: ``R`` (n, 3, 3), ``T`` (n, 3), ``velocity`` Ṫ and ``acceleration``
    T̈ (n, 3) in W, ``omega`` and ``alpha`` (n, 3) in B axes, ``jacobian`` (n, 6, k); with the
    jerks given, ``jerk`` T⃛ (n, 3) in W and ``alpha_dot`` α̇_B (n, 3) (else None)."""

    R: NDArray[np.float64]
    T: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    omega: NDArray[np.float64]
    alpha: NDArray[np.float64]
    jacobian: NDArray[np.float64]
    jerk: NDArray[np.float64] | None = None
    alpha_dot: NDArray[np.float64] | None = None


def _columns(chain: Chain, q: NDArray[np.float64], what: str) -> NDArray[np.float64]:
    k = len(chain.actuated)
    if q.ndim != 2 or q.shape[1] != k:
        raise RobotError(
            f'expected joint {what} of shape (n, {k}) for {", ".join(chain.actuated)}, '
            f'got {q.shape}'
        )
    return q


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """a × b of (3, n) columns (vectors kept as rows of x, y, z: contiguous, twice as fast as
    (n, 3) rows here, six times numpy's cross)."""
    return np.stack(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


def _times(R: NDArray[np.float64], C: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R C`` of (n, 3, 3) rotations and one (3, 3) matrix, as one BLAS product."""
    n = R.shape[0]
    return (R.reshape(3 * n, 3) @ C).reshape(n, 3, 3)


def _apply(R: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R v`` of (n, 3, 3) rotations and one (3,) vector."""
    n = R.shape[0]
    return (R.reshape(3 * n, 3) @ v).reshape(n, 3)


_Frame = tuple[NDArray[np.float64], NDArray[np.float64], Joint, int, float]


def _walk(
    joints: tuple[Joint, ...], q: NDArray[np.float64], column: dict[str, int], sign: float
) -> tuple[list[_Frame], NDArray[np.float64], NDArray[np.float64]]:
    """Down ``joints`` from the common ancestor c: each moving joint's frame ``F`` in c (its
    rotation and origin), and the last link's ``R_c``, ``p_c``."""
    n = q.shape[0]
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    p = np.zeros((n, 3))
    out: list[_Frame] = []
    for joint in joints:
        p = p + _apply(R, joint.origin[:3, 3])  # F = X origin
        R = _times(R, joint.origin[:3, :3])
        if not joint.moving:
            continue
        leader, mult, off = joint.mimic or (joint.name, 1.0, 0.0)
        col = column[leader]
        out.append((R, p, joint, col, sign * mult))
        value = mult * q[:, col] + off
        a = joint.axis
        if joint.type == 'prismatic':
            p = p + _apply(R, a) * value[:, None]
            continue
        # R exp(value a×) = cos R + sin R a× + (1 - cos) (R a) a^T  (Rodrigues)
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        c, s = np.cos(value)[:, None, None], np.sin(value)[:, None, None]
        R = c * R + s * _times(R, K) + (1.0 - c) * _apply(R, a)[:, :, None] * a[None, None, :]
    return out, R, p


def _twists(
    chain: Chain, q: NDArray[np.float64]
) -> tuple[NDArray, NDArray, list[tuple[NDArray, NDArray, int]]]:
    """R_W_B (n, 3, 3), T (3, n) and, from W to B, each moving joint's twist (s_w, s_v), each
    (3, n) (the factor σ × the mimic's multiplier folded in), with its column of q."""
    n = q.shape[0]
    column = {name: i for i, name in enumerate(chain.actuated)}
    up, R_cW, p_cW = _walk(chain.up, q, column, -1.0)
    down, R_cB, p_cB = _walk(chain.down, q, column, 1.0)
    # X_W_c = X_c_W^-1; frames and B in W
    R_Wc = np.swapaxes(R_cW, 1, 2)
    p_Wc = -np.einsum('nij,nj->ni', R_Wc, p_cW)

    def in_w(R: NDArray[np.float64], p: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        if not chain.up:
            return R, p
        return R_Wc @ R, p_Wc + np.einsum('nij,nj->ni', R_Wc, p)

    R, T = in_w(R_cB, p_cB)
    out = []
    # from W to B: the up joints from W's end (crossed child to parent), then the down ones
    for R_F, p_F, joint, col, factor in [*reversed(up), *down]:
        R_WF, p_WF = in_w(R_F, p_F)
        z = np.ascontiguousarray(_apply(R_WF, joint.axis).T)
        if joint.type == 'prismatic':
            s_w, s_v = np.zeros((3, n)), factor * z
        else:
            s_w = factor * z
            s_v = _cross(np.ascontiguousarray(p_WF.T), s_w)
        out.append((s_w, s_v, col))
    return R, np.ascontiguousarray(T.T), out


def position_jacobian(
    chain: Chain, q: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """B's origin T (n, 3) in W at joint positions ``q`` (n, k) and ``dT/dq`` (n, 3, k)."""
    q = _columns(chain, np.asarray(q, dtype=np.float64), 'positions')
    _, T, twists = _twists(chain, q)
    jac = np.zeros((q.shape[0], 3, len(chain.actuated)))
    for s_w, s_v, col in twists:
        jac[:, :, col] += (s_v + _cross(s_w, T)).T  # velocity of T per unit of q: v + ω × T
    return np.ascontiguousarray(T.T), jac


def body_motion(
    chain: Chain,
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    qddd: ArrayLike | None = None,
) -> BodyMotion:
    """The motion of B in W (module docstring) at joint positions, velocities and
    accelerations ``q``, ``qd``, ``qdd`` (n, k), columns as ``chain.actuated``; with the jerks
    ``qddd`` (n, k) also the jerk of B's origin and the rate of its angular acceleration."""
    q = _columns(chain, np.asarray(q, dtype=np.float64), 'positions')
    qd = _columns(chain, np.asarray(qd, dtype=np.float64), 'velocities')
    qdd = _columns(chain, np.asarray(qdd, dtype=np.float64), 'accelerations')
    q3 = None if qddd is None else _columns(chain, np.asarray(qddd, dtype=np.float64), 'jerks')
    n = q.shape[0]
    R, T, twists = _twists(chain, q)
    zero = np.zeros((3, n))
    w, v, al, a, dal, da = zero, zero, zero, zero, zero, zero  # V = (ω, v), A, Ȧ = (α̇, ȧ)
    jac = np.zeros((n, 6, len(chain.actuated)))
    for s_w, s_v, col in twists:
        rate, accel = qd[:, col], qdd[:, col]
        if q3 is not None:
            # Ȧ += S qddd + 2 Ṡ qdd + (A ×̂ S + V ×̂ Ṡ) qd, Ṡ = V ×̂ S (V, A: the joints before)
            sd_w, sd_v = _cross(w, s_w), _cross(w, s_v) + _cross(v, s_w)
            jerk = q3[:, col]
            dal = dal + s_w * jerk + 2 * sd_w * accel + (_cross(al, s_w) + _cross(w, sd_w)) * rate
            da = da + s_v * jerk + 2 * sd_v * accel
            da = da + (_cross(al, s_v) + _cross(a, s_w) + _cross(w, sd_v) + _cross(v, sd_w)) * rate
        # A += S qdd + (V ×̂ S) qd, then V += S qd (the factor holds σ and the mimic's multiplier)
        al = al + s_w * accel + _cross(w, s_w) * rate
        a = a + s_v * accel + (_cross(w, s_v) + _cross(v, s_w)) * rate
        w = w + s_w * rate
        v = v + s_v * rate
        jac[:, :3, col] += s_w.T
        jac[:, 3:, col] += (s_v + _cross(s_w, T)).T  # velocity of T: v + ω × T
    Tdot = v + _cross(w, T)
    Tdd = a + _cross(al, T) + _cross(w, Tdot)
    omega_B, alpha_B = np.einsum('nji,jn->ni', R, w), np.einsum('nji,jn->ni', R, al)
    jerk_W = alpha_dot = None
    if q3 is not None:
        jerk_W = (da + _cross(dal, T) + 2 * _cross(al, Tdot) + _cross(w, Tdd)).T
        alpha_dot = np.einsum('nji,jn->ni', R, dal) - _cross(omega_B.T, alpha_B.T).T
    return BodyMotion(R, T.T, Tdot.T, Tdd.T, omega_B, alpha_B, jac, jerk_W, alpha_dot)
