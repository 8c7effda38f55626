"""A robot's kinematic tree and forward kinematics, vectorised over samples.

A :class:`RobotModel` is the tree of a URDF (parsed by :mod:`fayet_ros.robot.urdf`): links joined
by joints, each joint with its parent and child link, its origin and axis. A :class:`Chain`
is the path through the tree from a base frame W to a body frame B (up from W to their
common ancestor, then down to B); :meth:`Chain.transforms` gives ``X_W_B`` at every sample
of joint positions at once. :class:`JointStatePoses` turns joint-state messages (arrays,
names in any order) into the pose arrays of the pipeline, and the wrench from the sensor's
frame into B's.

Symbols (SI units; transforms as in :mod:`fayet_ros.core.transforms`):

- joint j: ``origin`` ``X_parent_joint`` (4, 4), the joint frame in its parent link's frame
  (URDF ``<origin xyz rpy>``); ``axis`` (3,) unit vector in the joint frame; the child
  link's frame is the joint frame moved by the joint's position ``q`` [rad or m]:
  ``X_parent_child(q) = origin · M(q)``, with ``M(q) = [[exp(q axis×), 0], [0, 1]]``
  (revolute, continuous), ``[[E, q axis], [0, 1]]`` (prismatic), the identity (fixed)
- limits (URDF ``<limit>``, optional): ``lower``, ``upper`` [rad or m] (None for a continuous
  joint), ``velocity`` [rad/s or m/s], ``effort``; kept for motion design, not used by the
  forward kinematics
- mimic joint: ``q = multiplier · q_leader + offset`` (URDF ``<mimic>``), as
  robot_state_publisher computes it (a mimic joint's own value in a message is ignored)
- ``q`` (n, k): positions of the chain's k actuated joints, one row per sample
- pose of B in W: ``X_W_B = X_W_root^-1 X_root_B``, each a product of joint transforms

Errors a user can mend (a frame not in the model, a joint a message lacks, a joint type
without forward kinematics) are :class:`RobotError`.

Numpy only (part of the ROS-free core).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fayet_ros.bag.arrays import JointStates
from fayet_ros.core.rotations import rotation_vector_to_matrix
from fayet_ros.core.transforms import WrenchTransform, invert, to_pose

__all__ = [
    'JOINT_TYPES',
    'MOVING_TYPES',
    'RobotError',
    'JointLimit',
    'Joint',
    'RobotModel',
    'Chain',
    'ChainPoses',
    'JointStatePoses',
]


#: Joint types of a URDF; the first four have forward kinematics from one position each.
JOINT_TYPES = ('revolute', 'continuous', 'prismatic', 'fixed', 'floating', 'planar')


#: Joint types whose position comes from a joint state.
MOVING_TYPES = ('revolute', 'continuous', 'prismatic')


class RobotError(Exception):
    """A robot description or joint state that cannot give the pose asked for."""


@dataclass(frozen=True)
class JointLimit:
    """A joint's URDF ``<limit>`` (module docstring); None where the URDF gives none."""

    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    effort: float | None = None


@dataclass(frozen=True, eq=False)
class Joint:
    """One joint of the tree (module docstring): ``mimic`` = (leader, multiplier, offset),
    ``limit`` its URDF limits (None: no ``<limit>`` element)."""

    name: str
    type: str
    parent: str
    child: str
    origin: NDArray[np.float64]
    axis: NDArray[np.float64]
    mimic: tuple[str, float, float] | None = None
    limit: JointLimit | None = None

    def __post_init__(self) -> None:
        if self.type not in JOINT_TYPES:
            raise RobotError(
                f'joint {self.name!r}: expected a type in {", ".join(JOINT_TYPES)}, '
                f'got {self.type!r}'
            )
        origin = np.asarray(self.origin, dtype=np.float64)
        if origin.shape != (4, 4) or not np.all(np.isfinite(origin)):
            raise RobotError(f'joint {self.name!r}: expected a finite 4x4 origin')
        axis = np.asarray(self.axis, dtype=np.float64)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
        if self.type in MOVING_TYPES and not (norm > 0 and np.isfinite(norm)):
            raise RobotError(f'joint {self.name!r}: expected a non-zero axis, got {axis.tolist()}')
        object.__setattr__(self, 'origin', origin)
        object.__setattr__(self, 'axis', axis / norm if norm > 0 else np.array([1.0, 0, 0]))

    @property
    def moving(self) -> bool:
        return self.type in MOVING_TYPES

    def transforms(self, q: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """``X_parent_child(q)`` (n, 4, 4) at positions ``q`` (n,); (4, 4) when fixed."""
        if not self.moving or q is None:
            return self.origin
        n = q.shape[0]
        M = np.zeros((n, 4, 4))
        M[:, 3, 3] = 1.0
        if self.type == 'prismatic':
            M[:, :3, :3] = np.eye(3)
            M[:, :3, 3] = q[:, None] * self.axis  # M = [[E, q axis], [0, 1]]
        else:
            M[:, :3, :3] = rotation_vector_to_matrix(q[:, None] * self.axis)  # exp(q axis×)
        return self.origin @ M


@dataclass(eq=False)
class RobotModel:
    """The tree of a robot description: ``joints`` by name, ``links``, ``root`` (the one link
    that is no joint's child), ``name``, and ``notes`` (what the parser left out or could not
    use, for the user: mimic joints, unknown elements)."""

    name: str
    joints: dict[str, Joint]
    links: tuple[str, ...]
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._parent_joint: dict[str, Joint] = {}
        links = set(self.links)
        for joint in self.joints.values():
            for role, link in (('parent', joint.parent), ('child', joint.child)):
                if link not in links:
                    raise RobotError(
                        f'joint {joint.name!r}: its {role} link {link!r} is not a link of '
                        f'robot {self.name!r}'
                    )
            if joint.child in self._parent_joint:
                other = self._parent_joint[joint.child].name
                raise RobotError(
                    f'link {joint.child!r} is the child of two joints ({other!r}, '
                    f'{joint.name!r}): not a tree'
                )
            self._parent_joint[joint.child] = joint
        roots = [link for link in self.links if link not in self._parent_joint]
        if len(roots) != 1:
            raise RobotError(
                f'robot {self.name!r}: expected one root link, got '
                f'{", ".join(roots) if roots else "none (a loop)"}'
            )
        self.root = roots[0]
        # every link reaches the root (no loop hangs off the tree); each link is walked once,
        # so that a deep chain (a hostile description) costs O(links), not O(links^2)
        reaches = {self.root}
        for link in self.links:
            path: list[str] = []
            on_path: set[str] = set()
            while link not in reaches:
                path.append(link)
                on_path.add(link)
                link = self._parent_joint[link].parent
                if link in on_path:
                    raise RobotError(f'robot {self.name!r}: the joints form a loop at {link!r}')
            reaches.update(path)
        for joint in self.joints.values():
            if joint.mimic is not None:
                leader = self.joints.get(joint.mimic[0])
                if leader is None or not leader.moving or leader.mimic is not None:
                    raise RobotError(
                        f'joint {joint.name!r} mimics {joint.mimic[0]!r}, which is not an '
                        'actuated joint of the robot'
                    )

    def _path_to_root(self, link: str) -> list[Joint]:
        """The joints from ``link`` up to the root, child first."""
        path, seen = [], {link}
        while link in self._parent_joint:
            joint = self._parent_joint[link]
            path.append(joint)
            link = joint.parent
            if link in seen:
                raise RobotError(f'robot {self.name!r}: the joints form a loop at {link!r}')
            seen.add(link)
        return path

    def _check_frame(self, frame: str, what: str) -> None:
        if frame not in self.links:
            some = ', '.join(sorted(self.links)[:12])
            more = ', ...' if len(self.links) > 12 else ''
            raise RobotError(
                f'{what} {frame!r} is not a link of robot {self.name!r} (links: {some}{more})'
            )

    @property
    def mimic_joints(self) -> list[str]:
        return sorted(j.name for j in self.joints.values() if j.mimic is not None)

    def chain(self, base: str, tip: str) -> Chain:
        """The chain from the base frame W = ``base`` to the body frame B = ``tip``."""
        self._check_frame(base, 'base frame')
        self._check_frame(tip, 'body frame')
        up, down = self._path_to_root(base), self._path_to_root(tip)
        # drop the common part above the lowest common ancestor
        while up and down and up[-1] is down[-1]:
            up.pop()
            down.pop()
        for joint in up + down:
            if joint.type in ('floating', 'planar'):
                raise RobotError(
                    f'joint {joint.name!r} between {base!r} and {tip!r} is {joint.type}: its '
                    'pose is not given by one joint position'
                )
        return Chain(self, base, tip, tuple(reversed(up)), tuple(reversed(down)))


@dataclass(frozen=True, eq=False)
class Chain:
    """The joints from W to B: ``up`` are those from the common ancestor down to W (their
    transforms inverted), ``down`` from the common ancestor down to B, each root first."""

    model: RobotModel
    base: str
    tip: str
    up: tuple[Joint, ...]
    down: tuple[Joint, ...]
    _compiled: dict[str, tuple[list[tuple[NDArray, Joint]], NDArray]] = field(
        default_factory=dict, repr=False
    )

    @property
    def joints(self) -> tuple[Joint, ...]:
        return self.up + self.down

    @property
    def actuated(self) -> tuple[str, ...]:
        """Names of the joints whose positions a joint state must give, in chain order (the
        leaders of the chain's mimic joints included)."""
        names: list[str] = []
        for joint in self.joints:
            if joint.moving:
                name = joint.mimic[0] if joint.mimic else joint.name
                if name not in names:
                    names.append(name)
        return tuple(names)

    @property
    def fixed(self) -> bool:
        """No joint of the chain moves: ``X_W_B`` is constant."""
        return not any(j.moving for j in self.joints)

    def _steps(self, joints: tuple[Joint, ...]) -> tuple[list[tuple[NDArray, Joint]], NDArray]:
        """The joints as (constant transform before the joint, moving joint) pairs and the
        constant transform after the last moving one: consecutive fixed joints and each
        moving joint's origin folded into one matrix (computed once)."""
        steps: list[tuple[NDArray, Joint]] = []
        C = np.eye(4)
        for joint in joints:
            C = C @ joint.origin
            if joint.moving:
                steps.append((C, joint))
                C = np.eye(4)
        return steps, C

    def _product(
        self, part: str, values: Mapping[str, NDArray[np.float64]], n: int
    ) -> NDArray[np.float64]:
        """``X_ancestor_last`` (n, 4, 4) = product of ``X_parent_child(q)`` along ``joints``,
        as rotation R and translation p: ``p += R C_p; R = R C_R`` for each folded constant
        C, then the joint's motion ``R = R exp(q axis×)`` or ``p += R q axis``; ``part``: 'up'
        or 'down'."""
        if part not in self._compiled:
            self._compiled[part] = self._steps(self.up if part == 'up' else self.down)
        steps, tail = self._compiled[part]
        R = np.broadcast_to(np.eye(3), (n, 3, 3))
        p = np.zeros((n, 3))
        for C, joint in steps:
            p = p + R @ C[:3, 3]
            R = R @ C[:3, :3]
            if joint.mimic is not None:
                leader, multiplier, offset = joint.mimic
                q = multiplier * values[leader] + offset
            else:
                q = values[joint.name]
            a = joint.axis
            if joint.type == 'prismatic':
                p = p + (R @ a) * q[:, None]  # p += R (q axis)
                continue
            # Rodrigues with a unit axis: exp(q a×) = cos q E + sin q a× + (1 - cos q) a a^T
            c, sn = np.cos(q)[:, None, None], np.sin(q)[:, None, None]
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            R = R @ (c * np.eye(3) + sn * K + (1.0 - c) * np.outer(a, a))
        p = p + R @ tail[:3, 3]
        R = R @ tail[:3, :3]
        X = np.zeros((n, 4, 4))
        X[:, :3, :3] = R
        X[:, :3, 3] = p
        X[:, 3, 3] = 1.0
        return X

    def transforms(self, q: ArrayLike) -> NDArray[np.float64]:
        """``X_W_B`` (n, 4, 4) at joint positions ``q`` (n, k), columns as :attr:`actuated`."""
        q = np.asarray(q, dtype=np.float64)
        k = len(self.actuated)
        if q.ndim != 2 or q.shape[1] != k:
            raise RobotError(
                f'expected joint positions of shape (n, {k}) for {", ".join(self.actuated)}, '
                f'got {q.shape}'
            )
        values = {name: q[:, i] for i, name in enumerate(self.actuated)}
        n = q.shape[0]
        X_c_B = self._product('down', values, n)
        if not self.up:  # W is the common ancestor (e.g. the root)
            return X_c_B
        X_c_W = self._product('up', values, n)
        return invert(X_c_W) @ X_c_B  # X_W_B = X_c_W^-1 X_c_B

    def fixed_transform(self) -> NDArray[np.float64]:
        """``X_W_B`` (4, 4) of a chain of fixed joints only."""
        moving = [j.name for j in self.joints if j.moving]
        if moving:
            raise RobotError(
                f'{self.tip!r} is not rigidly attached to {self.base!r}: joint(s) '
                f'{", ".join(moving)} move between them'
            )
        return self.transforms(np.zeros((1, 0)))[0]


class _Group(Protocol):
    """Messages of one name list (``fayet_ros.bag.cdr.JointStateGroup``): their indices
    ``rows`` (m,) among the messages, ``names`` (k,), ``positions`` (m, k)."""

    @property
    def rows(self) -> NDArray[np.intp]: ...
    @property
    def names(self) -> tuple[str, ...]: ...
    @property
    def positions(self) -> NDArray[np.float64]: ...


@dataclass(frozen=True, eq=False)
class ChainPoses:
    """What :meth:`JointStatePoses.convert` made of some messages: the poses of B in W of
    the usable ones in message order (``stamps`` (n,), ``positions`` (n, 3),
    ``quaternions`` (n, 4)), the others counted by cause in ``rejected``
    (``joint_state_missing_joint``: some but not all joints of the chain;
    ``joint_state_other_joints``: none of them, e.g. a gripper's own joint states on the same
    topic), and ``missing``: for the first, the lacking joints and the names the message had."""

    stamps: NDArray[np.int64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    rejected: dict[str, int]
    missing: list[tuple[tuple[str, ...], tuple[str, ...]]]


class JointStatePoses:
    """Joint states → poses of B in W by forward kinematics (``chain``), and the wrench from
    the sensor's frame into B (``wrench``: None when they are the same frame)."""

    def __init__(
        self, model: RobotModel, *, base: str, body: str, sensor: str | None = None
    ) -> None:
        self.model = model
        self.chain = model.chain(base, body)
        self.wrench: WrenchTransform | None = None
        if sensor is not None and sensor != body:
            X = model.chain(body, sensor).fixed_transform()  # X_B_S
            self.wrench = WrenchTransform(X)
        self._columns: dict[tuple[str, ...], NDArray[np.intp] | None] = {}

    def missing(self, names: Sequence[str]) -> list[str]:
        """The chain's actuated joints that a message with ``names`` lacks."""
        have = set(names)
        return [n for n in self.chain.actuated if n not in have]

    def columns(self, names: tuple[str, ...]) -> NDArray[np.intp] | None:
        """Where each actuated joint of the chain is in a message with ``names`` (None when
        one is missing)."""
        if names not in self._columns:
            index = {n: i for i, n in enumerate(names)}
            if self.missing(names):
                self._columns[names] = None
            else:
                self._columns[names] = np.array([index[n] for n in self.chain.actuated], np.intp)
        return self._columns[names]

    def poses(
        self, states: JointStates
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Stamps, positions (n, 3) and quaternions (n, 4) of B in W at each joint state;
        :class:`RobotError` when the messages lack a joint of the chain."""
        cols = self.columns(states.names)
        if cols is None:
            raise RobotError(self.describe_missing(states.names))
        positions, quaternions = to_pose(self.chain.transforms(states.positions[:, cols]))
        return states.stamps, positions, quaternions

    def describe_missing(self, names: Sequence[str]) -> str:
        """One line: which joints of the chain a message with ``names`` lacks."""
        return (
            f'joint state lacks joint(s) {", ".join(self.missing(names))} of the chain '
            f'{self.chain.base} -> {self.chain.tip} (it has: {", ".join(names) or "none"})'
        )

    def convert(self, stamps: NDArray[np.int64], groups: Sequence[_Group]) -> ChainPoses:
        """The poses of B at messages with header ``stamps`` (n,) whose positions come in
        ``groups`` of one name list each (:class:`ChainPoses`)."""
        n = stamps.shape[0]
        positions, quaternions = np.zeros((n, 3)), np.zeros((n, 4))
        usable = np.zeros(n, bool)
        rejected: dict[str, int] = {}
        missing: list[tuple[tuple[str, ...], tuple[str, ...]]] = []
        for group in groups:
            cols = self.columns(group.names)
            if cols is None:
                lack = tuple(self.missing(group.names))
                cause = (
                    'joint_state_other_joints'
                    if len(lack) == len(self.chain.actuated) and lack
                    else 'joint_state_missing_joint'
                )
                rejected[cause] = rejected.get(cause, 0) + len(group.rows)
                if cause == 'joint_state_missing_joint':
                    missing.append((lack, group.names))
                continue
            X = self.chain.transforms(group.positions[:, cols])
            positions[group.rows], quaternions[group.rows] = to_pose(X)
            usable[group.rows] = True
        return ChainPoses(
            stamps[usable], positions[usable], quaternions[usable], rejected, missing
        )
