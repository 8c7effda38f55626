"""A body's shape as numbers, for priors read from files: the minimum-volume ellipsoid of a set
of points (Khachiyan's lifting, solved by a barrier method on a working set), the uniform-density
H of a closed triangle mesh (M39) and the edges that keep a mesh from being closed
(docs/method.md §3.14). The files themselves are read by :mod:`fayet_ros.pipeline.prior_files`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.core.priors import Bounds, PriorError

__all__ = ['min_volume_ellipsoid', 'bounds_of_points', 'mesh_pseudo_inertia', 'open_edges']

#: The minimum-volume ellipsoid adds at most this many of the points outside its working
#: set's ellipsoid per round (the farthest first): more make each Newton step slower, fewer
#: the rounds more.
_ADDED = 64
#: Newton steps per centring of its barrier, at most.
_NEWTON_STEPS = 100
# the upper triangle of a symmetric 4x4 W as 10 numbers: x^T W x = Σ _TWICE x_i x_j W_ij,
# and the symmetric basis matrices of those numbers
_UPPER = np.triu_indices(4)
_TWICE = np.where(_UPPER[0] == _UPPER[1], 1.0, 2.0)
_BASIS = np.zeros((10, 4, 4))
_BASIS[np.arange(10), _UPPER[0], _UPPER[1]] = 1.0
_BASIS[np.arange(10), _UPPER[1], _UPPER[0]] = 1.0
#: Triangles per block in mesh_pseudo_inertia: its memory stays a few MB for any mesh.
_BLOCK = 1 << 16


def _spanning_start(P: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices of a few extreme points that span the volume (Kumar & Yildirim's start): the
    extremes along the principal axes and the diagonals between them, then, while they lie on
    a plane or a line, the point farthest from their affine hull."""
    _, vectors = np.linalg.eigh(np.cov(P.T))
    signs = np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]]) / np.sqrt(3.0)
    proj = P @ np.concatenate([vectors, vectors @ signs.T], axis=1)
    S = np.unique(np.concatenate([proj.argmax(axis=0), proj.argmin(axis=0)]))
    scale = np.abs(P).max()
    while True:
        Q = P[S] - P[S].mean(axis=0)
        _, s, Vt = np.linalg.svd(Q, full_matrices=False)
        span = Vt[s > 1e-9 * scale]
        if span.shape[0] == P.shape[1]:
            return S
        R = P - P[S].mean(axis=0)
        R = R - (R @ span.T) @ span
        S = np.append(S, int(np.argmax(np.einsum('ij,ij->i', R, R))))


def _sym(w: NDArray[np.float64]) -> NDArray[np.float64]:
    # the symmetric 4x4 matrix of its upper triangle (10 numbers, row by row)
    W = np.empty((4, 4))
    W[_UPPER] = w
    W[_UPPER[1], _UPPER[0]] = w
    return W


def _centre(
    X: NDArray[np.float64], w: NDArray[np.float64], t: float
) -> tuple[NDArray[np.float64], int]:
    """The minimiser of ``t (-log det W) - Σ_i log(1 - x_i^T W x_i)`` over the upper triangle
    ``w`` of W, by damped Newton steps from a strictly feasible ``w``; and the steps taken."""
    A = X[:, _UPPER[0]] * X[:, _UPPER[1]] * _TWICE  # x_i^T W x_i = A_i . w

    def value(v: NDArray[np.float64]) -> float:
        s = 1.0 - A @ v
        if s.min() <= 0:
            return math.inf
        try:
            L = np.linalg.cholesky(_sym(v))
        except np.linalg.LinAlgError:
            return math.inf
        return float(-2.0 * t * np.log(np.diag(L)).sum() - np.log(s).sum())

    f = value(w)
    for steps in range(_NEWTON_STEPS):
        G = np.linalg.inv(_sym(w))
        s = 1.0 - A @ w
        grad = -t * _TWICE * G[_UPPER] + A.T @ (1.0 / s)
        GE = G @ _BASIS
        hess = t * np.einsum('pab,qba->pq', GE, GE) + (A / (s * s)[:, None]).T @ A
        dw = -np.linalg.solve(hess, grad)
        decrement = float(-grad @ dw)  # the Newton decrement squared
        if decrement <= 1e-12:
            return w, steps
        step = 1.0  # backtracking (Armijo), which also keeps W > 0 and every point inside
        while (fn := value(w + step * dw)) > f - 0.25 * step * decrement:
            step *= 0.5
            if step < 1e-12:
                return w, steps
        w, f = w + step * dw, fn
    return w, _NEWTON_STEPS


def _lifted_ellipsoid(
    X: NDArray[np.float64], W: NDArray[np.float64], tol: float
) -> NDArray[np.float64]:
    """W of the minimum-volume ellipsoid ``x^T W x <= 1`` centred at 0 that holds the points
    X (n, 4), by the barrier method from a W that holds them strictly: the centres for
    ``t = 1, 20, 400, ...`` until the duality gap ``n / t`` (in ``log det W``) is below ``tol``."""
    w, t = W[_UPPER].copy(), 1.0
    while True:
        w, _ = _centre(X, w, t)
        if X.shape[0] / t <= tol:
            return _sym(w)
        t *= 20.0


def min_volume_ellipsoid(
    points: ArrayLike, *, tol: float = 1e-9
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(c, A)``: the minimum-volume ellipsoid ``(r - c)^T A (r - c) <= 1`` enclosing the
    points (n, 3), scaled so that every point lies inside.

    Khachiyan's lifting: the points ``x = [r; 1]`` in 4-D, the smallest ellipsoid
    ``x^T W x <= 1`` centred at 0 that holds them (convex in the 10 numbers of W), cut by the
    plane ``x_4 = 1``. Solved by a barrier method with Newton steps, to a duality gap of
    ``tol`` in ``log det W``, on a working set (Sun & Freund 2004): a few extreme points to
    start, then after each solve the farthest of the points outside its ellipsoid (by more
    than ``tol``) are added. Only the few points that can touch the ellipsoid enter the
    solve, and each round costs one pass over all of them.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 4 or not np.all(np.isfinite(P)):
        raise PriorError(f'Expected at least 4 finite points of shape (n, 3), got {P.shape}.')
    spread = P - P.mean(axis=0)
    if np.linalg.matrix_rank(spread, tol=1e-9 * max(np.abs(spread).max(), 1e-300)) < 3:
        raise PriorError('Expected points that span a volume, got points on a plane or a line.')
    # the ellipsoid is affine-equivariant: solved for the points in a unit box about 0
    lo, hi = P.min(axis=0), P.max(axis=0)
    origin, size = 0.5 * (lo + hi), float((hi - lo).max())
    U = (P - origin) / size
    X = np.concatenate([U, np.ones((U.shape[0], 1))], axis=1)  # lifted points (n, 4)
    S = _spanning_start(U)
    M = np.linalg.inv(X[S].T @ X[S] / S.size)  # the start's ellipsoid, shrunk to hold it
    W = M / (1.01 * np.einsum('ij,jk,ik->i', X[S], M, X[S]).max())
    while True:
        W = _lifted_ellipsoid(X[S], W, tol)
        q = np.einsum('ij,jk,ik->i', X, W, X)
        outside = np.flatnonzero(q > 1.0 + tol)
        if outside.size == 0:
            break
        S = np.concatenate([S, outside[np.argsort(q[outside])[::-1][:_ADDED]]])
        W = W / (q.max() * (1.0 + 1e-3))  # holds the new working set strictly
    # the cut x_4 = 1: r^T W11 r + 2 w^T r + w44 <= 1, i.e. (r - c)^T W11 (r - c) <= rho
    c = -np.linalg.solve(W[:3, :3], W[:3, 3])
    A = W[:3, :3] / (1.0 - W[3, 3] - float(W[:3, 3] @ c))
    A = A / float(np.einsum('ij,jk,ik->i', U - c, A, U - c).max())
    A = A / size**2
    return origin + size * c, 0.5 * (A + A.T)


def bounds_of_points(points: ArrayLike, *, source: str = 'points') -> Bounds:
    """The minimum-volume ellipsoid enclosing the points (a mesh's vertices, a point
    cloud), with the slabs of their axis-aligned box."""
    P = np.asarray(points, dtype=np.float64)
    c, A = min_volume_ellipsoid(P)
    box = Bounds.box(P.min(axis=0), P.max(axis=0), source=source)
    ell = Bounds.ellipsoid(c, A, source=source)
    return box.join(ell, source=source)


def mesh_pseudo_inertia(
    vertices: ArrayLike, faces: ArrayLike, *, density: float = 1.0
) -> NDArray[np.float64]:
    """H (4, 4) of the solid bounded by a closed, consistently oriented triangle mesh at
    uniform ``density`` [kg/m^3]: the sum over faces of the signed tetrahedra (origin, a, b,
    c), each ``∫ r~ r~^T dV = V/20 (Σ_i v~_i v~_i^T + (Σ_i v~_i)(Σ_i v~_i)^T)`` over its four
    vertices in homogeneous coordinates ``v~ = [v; 1]`` (exact for a polyhedron) (M39). The
    sign is that of the enclosed volume: inward-facing normals are turned outward."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or F.shape[0] < 4:
        raise PriorError(
            f'Expected vertices (n, 3) and at least 4 triangles (m, 3), got {V.shape}, {F.shape}.'
        )
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise PriorError(
            f'Expected triangles of vertex indices 0 .. {V.shape[0] - 1}, got indices '
            f'{F.min()} .. {F.max()}.'
        )
    origin = np.array([0.0, 0.0, 0.0, 1.0])
    H = np.zeros((4, 4))
    for first in range(0, F.shape[0], _BLOCK):  # in blocks: no (m, 4, 4) arrays
        tri = V[F[first : first + _BLOCK]]  # (b, 3, 3): a, b, c of each face
        w = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 120.0  # V / 20
        h = np.concatenate([tri, np.ones((tri.shape[0], 3, 1))], axis=2)  # (b, 3, 4)
        total = h.sum(axis=1) + origin  # Σ of the four homogeneous vertices
        flat = h.reshape(-1, 4)
        H += (flat * np.repeat(w, 3)[:, None]).T @ flat  # Σ V/20 (a a^T + b b^T + c c^T)
        H += (total * w[:, None]).T @ total + w.sum() * np.outer(origin, origin)
    if H[3, 3] < 0:
        H = -H
    return density * H


def open_edges(faces: ArrayLike) -> int:
    """How many directed edges of the triangles have no opposite edge: 0 for a closed,
    consistently oriented surface (what the tetrahedra of :func:`mesh_pseudo_inertia` need),
    also when several closed bodies touch along shared faces (a multi-part CAD export).

    Per vertex pair {a, b}: ``|#(a -> b) - #(b -> a)|``, summed; the pairs by one sort of the
    edges (O(m log m) time, O(m) memory for m triangles)."""
    F = np.asarray(faces, dtype=np.int64)
    if F.size == 0:
        return 0
    if F.ndim != 2 or F.shape[1] != 3 or F.min() < 0:
        raise PriorError(f'Expected triangles (m, 3) of vertex indices >= 0, got {F.shape}.')
    tail, head = F.ravel(), F[:, [1, 2, 0]].ravel()  # edges a->b, b->c, c->a of each triangle
    if int(F.max()) >= 1 << 31:  # (a packed key needs n^2 < 2^63)
        _, F = np.unique(F, return_inverse=True)
        tail, head = F.ravel(), F.reshape(-1, 3)[:, [1, 2, 0]].ravel()
    n = int(max(tail.max(), head.max())) + 1
    key = np.minimum(tail, head) * n + np.maximum(tail, head)  # the pair, either direction
    direction = np.sign(head - tail)  # +1 from the smaller index, -1 back, 0 a degenerate edge
    order = np.argsort(key, kind='stable')
    key, direction = key[order], direction[order]
    del order
    runs = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
    return int(np.abs(np.add.reduceat(direction, runs)).sum())
