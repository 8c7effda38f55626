"""Poses from recorded TF (``/tf``, ``/tf_static``): a transform tree, interpolated as tf2
does, streamed.

What robot_state_publisher records: each message carries transforms ``parent → child``
(translation, rotation) with a header stamp; a frame has at most one parent; static
transforms hold at all times. The pose of a body frame B in a base frame W at time t is the
product of the transforms along the tree's path from W to B (up from W to the common
ancestor, inverted, then down to B), each moving edge interpolated at t between its two
recorded samples around t: the translation linearly, the rotation by slerp, and never
extrapolated (tf2's ``lookupTransform``).

:class:`TfPoses` takes the transforms chunk by chunk (a bag read in log order) and gives the
poses of B in W at the stamps of the chain's moving edges as soon as every moving edge has a
sample at or after them: memory holds only what is not yet interpolated.

Symbols: ``X`` transforms as in :mod:`fayet_ros.core.transforms`; stamps int ns; quaternions
x, y, z, w. Errors (a frame not in the tree, no path, a body that moves with respect to the
sensor) are :class:`TfError`. Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.arrays import TfTransforms
from fayet_ros.core.transforms import WrenchTransform, from_pose, invert, to_pose

__all__ = ['TfError', 'TfTransforms', 'slerp', 'TfTree', 'TfPoses']

# Data held for a TF tree that is not complete yet (no path from W to B) before giving up
MAX_PENDING = 500_000


class TfError(Exception):
    """The recorded TF cannot give the pose asked for (a frame missing, a broken chain)."""


def slerp(q0: NDArray[np.float64], q1: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray:
    """Spherical linear interpolation (n, 4) from unit quaternions ``q0`` to ``q1`` (n, 4) at
    fractions ``u`` (n,) in [0, 1], along the shorter arc (q and -q are one rotation)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-6
    sin = np.where(small, 1.0, np.sin(theta))
    # q = (sin((1-u)θ) q0 + sin(uθ) q1) / sin θ; linear (then normalised) for tiny θ
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / sin)
    w1 = np.where(small, u, np.sin(u * theta) / sin)
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class _Edge:
    """The samples of one moving edge not yet needed no more (stamp order)."""

    def __init__(self, parent: str) -> None:
        self.parent = parent
        self.stamps = np.zeros(0, np.int64)
        self.translations = np.zeros((0, 3))
        self.rotations = np.zeros((0, 4))

    def add(self, stamps: NDArray[np.int64], t: NDArray, r: NDArray) -> None:
        stamps = np.concatenate([self.stamps, stamps])
        order = np.argsort(stamps, kind='stable')
        stamps = stamps[order]
        keep = np.ones(stamps.size, bool)
        keep[1:] = stamps[1:] != stamps[:-1]  # a repeated stamp: the first one
        self.stamps = stamps[keep]
        self.translations = np.concatenate([self.translations, t])[order][keep]
        self.rotations = np.concatenate([self.rotations, r])[order][keep]

    @property
    def last(self) -> int | None:
        return int(self.stamps[-1]) if self.stamps.size else None

    def at(self, t: NDArray[np.int64]) -> NDArray[np.float64]:
        """``X_parent_child`` (n, 4, 4) at stamps ``t`` within the samples' span."""
        s = self.stamps
        k = np.clip(np.searchsorted(s, t, side='right') - 1, 0, max(s.size - 2, 0))
        if s.size == 1:
            return np.broadcast_to(from_pose(self.translations[0], self.rotations[0]),
                                   (t.size, 4, 4)).copy()  # fmt: skip
        span = (s[k + 1] - s[k]).astype(np.float64)
        u = np.clip((t - s[k]).astype(np.float64) / span, 0.0, 1.0)
        p = self.translations[k] + u[:, None] * (self.translations[k + 1] - self.translations[k])
        q = slerp(self.rotations[k], self.rotations[k + 1], u)
        return from_pose(p, q)

    def trim(self, before: int) -> None:
        """Forget the samples no longer needed for stamps >= ``before`` (keep the one at or
        just before it)."""
        k = int(np.searchsorted(self.stamps, before, side='right')) - 1
        if k > 0:
            self.stamps = self.stamps[k:]
            self.translations = self.translations[k:]
            self.rotations = self.rotations[k:]


class TfTree:
    """Every frame's parent, the static transforms, and the moving edges' samples."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.static: dict[str, NDArray[np.float64]] = {}  # child -> X_parent_child
        self.moving: dict[str, _Edge] = {}
        self.conflicts: Counter = Counter()  # frames given a second parent (ignored)

    def add(self, tf: TfTransforms, *, static: bool) -> None:
        if not len(tf):
            return
        by_child: dict[str, list[int]] = {}
        for i, (parent, child) in enumerate(zip(tf.parents, tf.children, strict=True)):
            if self.parent.setdefault(child, parent) != parent:
                self.conflicts[child] += 1
                continue
            by_child.setdefault(child, []).append(i)
        for child, rows in by_child.items():
            idx = np.array(rows, np.intp)
            if static:
                last = idx[-1]  # the latest /tf_static message holds
                self.static[child] = from_pose(tf.translations[last], tf.rotations[last])
                self.moving.pop(child, None)
            else:
                edge = self.moving.setdefault(child, _Edge(self.parent[child]))
                edge.add(tf.stamps[idx], tf.translations[idx], tf.rotations[idx])

    @property
    def frames(self) -> set[str]:
        return set(self.parent) | set(self.parent.values())

    def top(self, frame: str) -> str:
        """The root of the tree that ``frame`` is in."""
        seen = {frame}
        while frame in self.parent:
            frame = self.parent[frame]
            if frame in seen:
                raise TfError(f'the TF tree has a loop at {frame!r}')
            seen.add(frame)
        return frame

    def _up(self, frame: str) -> list[str]:
        """``frame`` and its ancestors, up to its root."""
        path = [frame]
        while path[-1] in self.parent:
            path.append(self.parent[path[-1]])
            if len(path) > len(self.parent) + 1:
                raise TfError(f'the TF tree has a loop at {frame!r}')
        return path

    def path(self, base: str, body: str) -> tuple[list[str], list[str]]:
        """The children whose edges lead from the common ancestor to ``base`` and to
        ``body`` (root first); :class:`TfError` when there is no such path."""
        frames = self.frames
        for what, frame in (('base frame', base), ('body frame', body)):
            if frame not in frames:
                known = ', '.join(sorted(frames)[:15]) or 'none'
                raise TfError(f'{what} {frame!r} is not in the recorded TF (frames: {known})')
        up_w, up_b = self._up(base), self._up(body)
        if up_w[-1] != up_b[-1]:
            raise TfError(
                f'broken TF chain: no transform path from {base!r} to {body!r} ({body!r} '
                f'hangs from {up_b[-1]!r}, {base!r} from {up_w[-1]!r}: no transform joins them)'
            )
        while len(up_w) > 1 and len(up_b) > 1 and up_w[-2] == up_b[-2]:
            up_w.pop()
            up_b.pop()
        return list(reversed(up_w[:-1])), list(reversed(up_b[:-1]))

    def product(self, children: list[str], t: NDArray[np.int64]) -> NDArray[np.float64]:
        """``X_ancestor_last`` (n, 4, 4) along the edges into ``children`` at stamps ``t``."""
        X = np.broadcast_to(np.eye(4), (t.size, 4, 4))
        for child in children:
            X = X @ (self.static[child] if child in self.static else self.moving[child].at(t))
        return X

    def fixed(self, a: str, b: str) -> NDArray[np.float64]:
        """``X_a_b`` (4, 4) of two frames joined by static transforms only."""
        up, down = self.path(a, b)
        moving = [c for c in up + down if c not in self.static]
        if moving:
            raise TfError(
                f'{b!r} is not rigidly attached to {a!r} in /tf_static: the transform(s) to '
                f'{", ".join(repr(c) for c in moving)} are not static'
            )
        X_up = self.product(up, np.zeros(1, np.int64)) if up else np.eye(4)[None]
        X_down = self.product(down, np.zeros(1, np.int64)) if down else np.eye(4)[None]
        return (invert(X_up) @ X_down)[0]


class TfPoses:
    """Streamed poses of B (``body``) in W (``base``; None = the root of B's tree) from TF
    transforms; the wrench from the sensor's frame ``sensor`` into B (``wrench``)."""

    def __init__(self, *, base: str | None, body: str, sensor: str | None = None) -> None:
        self.tree = TfTree()
        self.base_arg, self.body, self.sensor = base, body, sensor
        self.base: str | None = None
        self._up: list[str] = []
        self._down: list[str] = []
        self.wrench: WrenchTransform | None = None
        self._done: int | None = None  # newest stamp given so far
        self._resolved = False
        self._pending = 0
        self.skipped: Counter = Counter()  # samples without a pose (cause: count)

    def add(self, tf: TfTransforms, *, static: bool) -> None:
        self.tree.add(tf, static=static)
        self._pending += len(tf)

    def _resolve(self, final: bool) -> bool:
        if self._resolved:
            return True
        try:
            if self.body not in self.tree.frames:
                known = ', '.join(sorted(self.tree.frames)[:15]) or 'none'
                raise TfError(
                    f'body frame {self.body!r} is not in the recorded TF (frames: {known})'
                )
            base = self.base_arg if self.base_arg is not None else self.tree.top(self.body)
            up, down = self.tree.path(base, self.body)
            moving = [c for c in up + down if c not in self.tree.static]
            if not moving and not final:
                raise TfError('no moving transform yet')
            wrench = None
            if self.sensor is not None and self.sensor != self.body:
                wrench = WrenchTransform(self.tree.fixed(self.body, self.sensor))
        except TfError:
            if final or self._pending > MAX_PENDING:
                raise
            return False
        self.base, self._up, self._down, self.wrench = base, up, down, wrench
        self._resolved = True
        return True

    @property
    def moving(self) -> list[str]:
        return [c for c in self._up + self._down if c not in self.tree.static]

    def poses(
        self, *, final: bool = False
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Stamps, positions (n, 3), quaternions (n, 4) of B in W at the chain's new stamps
        that every moving edge brackets (``final``: the last ones; a chain still broken then
        is a :class:`TfError`)."""
        empty = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
        if not self._resolve(final):
            return empty
        edges = [self.tree.moving[c] for c in self.moving if c in self.tree.moving]
        if not edges:
            raise TfError(
                f'no recorded transform moves {self.body!r} in {self.base!r}: the chain is static'
            )
        if any(e.last is None for e in edges):
            return empty
        horizon = min(int(e.last) for e in edges)  # type: ignore[arg-type]
        first = max(int(e.stamps[0]) for e in edges)
        stamps = np.sort(np.concatenate([e.stamps for e in edges]))
        keep = np.ones(stamps.size, bool)
        keep[1:] = stamps[1:] != stamps[:-1]
        stamps = stamps[keep]
        lo = self._done if self._done is not None else -(2**62)
        new = stamps[(stamps > lo) & (stamps <= horizon)]
        early = new < first  # before an edge's first sample: tf2 would not extrapolate
        if early.any():
            self.skipped['tf_extrapolation'] += int(early.sum())
            new = new[~early]
        if new.size:
            self._done = int(new[-1])
            X = invert(self.tree.product(self._up, new)) @ self.tree.product(self._down, new)
        for e in edges:
            e.trim(horizon)
        self._pending = sum(e.stamps.size for e in edges)
        if not new.size:
            return empty
        positions, quaternions = to_pose(X)
        return new, positions, quaternions
