"""URDF robot descriptions → :class:`fayet_ros.robot.model.RobotModel`.

Parsed by ``urdf_parser_py`` (the ROS project's URDF parser, ros/urdf_parser_py, on the
standard library's ElementTree): only the kinematics are kept (links, and for each joint its
type, parent and child link, ``<origin xyz rpy>``, ``<axis xyz>``, ``<mimic>``, and
``<limit>`` for motion design); meshes are not needed. :func:`link_inertials` reads the links'
``<inertial>`` elements (a prior body). What the parser reports as it goes (unknown elements,
...) is collected in the model's ``notes`` instead of being printed.

URDF defaults (the URDF specification): origin xyz 0 0 0 and rpy 0 0 0, axis 1 0 0, mimic
multiplier 1 and offset 0. Any failure (not XML, not a URDF, a required attribute missing, a
joint whose links do not exist, not a tree) is a :class:`~fayet_ros.robot.model.RobotError` that
says what was wrong, in one line.
"""

from __future__ import annotations

from contextlib import contextmanager
import os
from typing import Any, Iterator

import numpy as np

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.core.transforms import homogeneous, rpy_to_matrix
from fayet_ros.errors import one_line
from fayet_ros.robot.model import Joint, JointLimit, RobotError, RobotModel

__all__ = ['parse_urdf', 'load_urdf', 'link_inertials']


@contextmanager
def _collected(notes: list[str]) -> Iterator[Any]:
    """urdf_parser_py with its error hook (by default, a write to stderr) collecting into
    ``notes`` instead."""
    from urdf_parser_py import urdf, xml_reflection  # 50 ms: imported when a URDF is read

    core = xml_reflection.core
    previous = core.on_error
    core.on_error = lambda message: notes.append(' '.join(str(message).split()))
    try:
        yield urdf
    finally:
        core.on_error = previous


def _vector(value: Any, default: tuple[float, float, float], what: str) -> np.ndarray:
    v = np.asarray(default if value is None else value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise RobotError(f'{what}: expected 3 finite numbers, got {value!r}')
    return v


def _limit(value: Any, what: str) -> JointLimit | None:
    """The ``<limit>`` of a joint, each attribute a finite number or None."""
    if value is None:
        return None
    numbers: dict[str, float | None] = {}
    for key in ('lower', 'upper', 'velocity', 'effort'):
        v = getattr(value, key, None)
        if v is not None:
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise RobotError(f'{what} limit {key}: expected a number, got {v!r}') from None
            if not np.isfinite(v):
                raise RobotError(f'{what} limit {key}: expected a finite number, got {v}')
        numbers[key] = v
    return JointLimit(**numbers)


def parse_urdf(text: str, *, source: str = 'the robot description') -> RobotModel:
    """The model of a URDF document ``text`` (``source`` names it in errors)."""
    if not isinstance(text, str) or not text.strip():
        raise RobotError(f'{source} is empty: expected a URDF document')
    notes: list[str] = []
    try:
        with _collected(notes) as urdf:
            robot = urdf.Robot.from_xml_string(text.encode('utf-8'))
    except RobotError:
        raise
    except Exception as err:  # noqa: BLE001 - ElementTree, urdf_parser_py and its asserts
        raise RobotError(f'{source} is not a valid URDF: {one_line(err)}') from None
    name = str(getattr(robot, 'name', '') or 'robot')
    links = tuple(str(link.name) for link in getattr(robot, 'links', []) or [])
    if not links:
        raise RobotError(f'{source} is not a valid URDF: no <link> in robot {name!r}')
    joints: dict[str, Joint] = {}
    for j in getattr(robot, 'joints', []) or []:
        what = f'{source}: joint {j.name!r}'
        if j.name in joints:
            raise RobotError(f'{source}: two joints named {j.name!r}')
        origin = j.origin
        xyz = _vector(getattr(origin, 'xyz', None), (0.0, 0.0, 0.0), f'{what} origin xyz')
        rpy = _vector(getattr(origin, 'rpy', None), (0.0, 0.0, 0.0), f'{what} origin rpy')
        axis = _vector(j.axis, (1.0, 0.0, 0.0), f'{what} axis')
        mimic = None
        if j.mimic is not None:
            multiplier = 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier)
            offset = 0.0 if j.mimic.offset is None else float(j.mimic.offset)
            mimic = (str(j.mimic.joint), multiplier, offset)
        joints[j.name] = Joint(
            name=str(j.name),
            type=str(j.type),
            parent=str(j.parent),
            child=str(j.child),
            origin=homogeneous(rpy_to_matrix(rpy), xyz),
            axis=axis,
            mimic=mimic,
            limit=_limit(getattr(j, 'limit', None), what),
        )
    model = RobotModel(name, joints, links, notes)
    for joint in model.mimic_joints:
        leader, multiplier, offset = joints[joint].mimic  # type: ignore[misc]
        notes.append(
            f'mimic joint {joint} = {multiplier:g} * {leader} + {offset:g} (computed from '
            f'{leader}, as robot_state_publisher does)'
        )
    return model


def load_urdf(path: str | os.PathLike[str]) -> RobotModel:
    """The model of the URDF file at ``path``."""
    name = os.fspath(path)
    try:
        with open(name, encoding='utf-8') as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else one_line(err)
        raise RobotError(f'cannot read URDF file {name!r}: {reason}') from None
    return parse_urdf(text, source=f'URDF file {name!r}')


def link_inertials(text: str, *, source: str = 'the URDF') -> dict[str, InertialParameters]:
    """The ``<inertial>`` of each link that has one, by link name, of a URDF document or of a
    lone ``<link>`` (as ``fayet_identify --format urdf`` writes it): the mass, the COM and the
    inertia about it in the link's frame (the inertial's ``<origin rpy>`` turns the inertia
    into the link's axes). A RobotError when the text is neither or a value is not a finite
    number (a mass not > 0)."""
    notes: list[str] = []
    try:
        with _collected(notes) as urdf:
            data = text.encode('utf-8')
            # a lone <link> parses as a robot without links
            links = urdf.Robot.from_xml_string(data).links or [urdf.Link.from_xml_string(data)]
    except Exception as err:  # noqa: BLE001 - ElementTree, urdf_parser_py and its asserts
        raise RobotError(f'{source} is not a valid URDF: {one_line(err)}') from None
    out = {}
    for link in links:
        inertial = link.inertial
        if inertial is None:
            continue
        what = f'{source}: link {link.name!r} <inertial>'
        if inertial.mass is None or inertial.inertia is None:
            raise RobotError(f'{what} needs a <mass> and an <inertia>')
        mass = float(inertial.mass)
        if not mass > 0 or not np.isfinite(mass):
            raise RobotError(f'{what}: expected a mass > 0, got {mass}')
        I_frame = np.asarray(inertial.inertia.to_matrix(), dtype=np.float64)  # its own axes
        if not np.all(np.isfinite(I_frame)):
            raise RobotError(
                f'{what}: expected finite numbers in <inertia>, got {I_frame.tolist()}'
            )
        origin = inertial.origin
        xyz = _vector(getattr(origin, 'xyz', None), (0.0, 0.0, 0.0), f'{what} origin xyz')
        R = rpy_to_matrix(
            _vector(getattr(origin, 'rpy', None), (0.0, 0.0, 0.0), f'{what} origin rpy')
        )
        out[str(link.name)] = InertialParameters(mass, xyz, R @ I_frame @ R.T)
    return out
