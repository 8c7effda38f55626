"""An estimate as the fields of ``geometry_msgs/Inertia`` and back. No ROS here: messages
are read and filled through their field names, which rclpy's and rosbags' message classes
share."""

from __future__ import annotations

from typing import Any

import numpy as np

from fayet_ros.core.inertia import InertialParameters

__all__ = ['inertia_fields', 'fill_inertia', 'parameters_of_inertia']


def inertia_fields(p: InertialParameters) -> dict[str, Any]:
    """The fields of a ``geometry_msgs/Inertia``: ``m``, ``com`` (x, y, z), ``ixx`` .. ``izz``
    (inertia about the COM, URDF convention ``ixy = -∫ x y dm``)."""
    I_G = p.inertia
    return {
        'm': float(p.mass),
        'com': tuple(float(c) for c in p.com),
        'ixx': float(I_G[0, 0]),
        'ixy': float(I_G[0, 1]),
        'ixz': float(I_G[0, 2]),
        'iyy': float(I_G[1, 1]),
        'iyz': float(I_G[1, 2]),
        'izz': float(I_G[2, 2]),
    }


def fill_inertia(msg: Any, p: InertialParameters) -> Any:
    """Fill a ``geometry_msgs/Inertia`` message object from p; returns it."""
    f = inertia_fields(p)
    msg.m = f['m']
    msg.com.x, msg.com.y, msg.com.z = f['com']
    for name in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'):
        setattr(msg, name, f[name])
    return msg


def parameters_of_inertia(m: Any) -> InertialParameters:
    """InertialParameters of a ``geometry_msgs/Inertia`` message (any message class)."""
    inertia = [[m.ixx, m.ixy, m.ixz], [m.ixy, m.iyy, m.iyz], [m.ixz, m.iyz, m.izz]]
    return InertialParameters(m.m, np.array([m.com.x, m.com.y, m.com.z]), np.array(inertia))
