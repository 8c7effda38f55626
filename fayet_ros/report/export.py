"""The estimate for a controller: a URDF ``<link>``, the parameters of ros2_control's
gravity compensation filter, and the files of the node's ``~/save``."""

from __future__ import annotations

from collections.abc import Sequence
import json

import numpy as np
from numpy.typing import NDArray

from fayet_ros.core.inertia import InertialParameters
from fayet_ros.pipeline.config import PipelineSettings
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.report.as_json import estimate_json, settings_json
from fayet_ros.report.messages import inertia_fields

__all__ = ['urdf_link', 'gravity_compensation_yaml', 'saved_texts']


def urdf_link(p: InertialParameters, link_name: str = 'payload') -> str:
    """A URDF ``<link>`` with one ``<inertial>``: origin at the COM (rpy 0, the B axes), the
    mass and the inertia about the COM (URDF convention, ``ixy = -∫ x y dm``)."""
    from xml.sax.saxutils import quoteattr

    def num(x: float) -> str:
        return repr(float(x))

    c, f = p.com, inertia_fields(p)
    inertia = ' '.join(f'{k}="{num(f[k])}"' for k in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'))
    return '\n'.join([
        f'<link name={quoteattr(link_name)}>',
        '  <inertial>',
        f'    <origin xyz="{num(c[0])} {num(c[1])} {num(c[2])}" rpy="0 0 0"/>',
        f'    <mass value="{num(p.mass)}"/>',
        f'    <inertia {inertia}/>',
        '  </inertial>',
        '</link>',
    ])  # fmt: skip


def gravity_compensation_yaml(
    est: Estimate,
    *,
    sensor_frame: str,
    world_frame: str,
    gravity: Sequence[float],
    sensor_in_body: NDArray | None = None,
) -> str:
    """The parameters of ros2_control's GravityCompensation filter (control_toolbox
    ``control_filters/GravityCompensationWrench``: ``tool.CoG`` in the sensor frame,
    ``tool.mass``, ``tool.gravity_field`` in the world frame), and the sensor's offset (not a
    parameter of the filter: subtract it from the wrench first, or zero the sensor with it).
    ``sensor_in_body``: the pose X_B_S (4, 4) of the sensor's frame in B when the wrench was
    moved from S into B (the COM is then given in S, as the filter reads it)."""
    import yaml

    p = est.parameters
    if p is None:
        raise ValueError('no estimate with a positive mass to write')
    bias = est.bias if est.bias is not None else (np.zeros(3), np.zeros(3))
    com = np.asarray(p.com)
    if sensor_in_body is not None:  # c_S = R^T (c_B - p), X_B_S = [[R, p], [0, 1]]
        X = np.asarray(sensor_in_body)
        com = X[:3, :3].T @ (com - X[:3, 3])
    doc = {
        'gravity_compensation': {
            'type': 'control_filters/GravityCompensationWrench',
            'params': {
                'world_frame': world_frame,
                'sensor_frame': sensor_frame,
                'tool': {
                    'CoG': [float(x) for x in com],
                    'mass': float(p.mass),
                    'gravity_field': [float(g) for g in gravity],
                },
            },
        },
        'sensor_offset': {
            'frame_id': sensor_frame,
            'force': [float(x) for x in bias[0]],
            'torque': [float(x) for x in bias[1]],
            'estimated': est.bias is not None,
        },
    }
    head = (
        '# fayet_ros: the payload for ros2_control (control_toolbox GravityCompensation filter;\n'
        '# releases before tool.* take CoG.pos = tool.CoG and CoG.force = mass x gravity_field).\n'
        '# sensor_offset is what the sensor reads with no load: subtract it first.\n'
    )
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def saved_texts(
    est: Estimate,
    settings: PipelineSettings,
    *,
    link_name: str,
    sensor_frame: str,
    world_frame: str,
    sensor_in_body: NDArray | None = None,
) -> dict[str, str]:
    """The files of the node's ``~/save`` by suffix: ``.urdf`` (:func:`urdf_link`),
    ``.yaml`` (:func:`gravity_compensation_yaml`) and ``.json`` (the estimate and the
    settings)."""
    if est.parameters is None:
        raise ValueError('no estimate with a positive mass to write')
    as_json = {**estimate_json(est), 'settings': settings_json(settings)}
    return {
        '.urdf': urdf_link(est.parameters, link_name) + '\n',
        '.yaml': gravity_compensation_yaml(
            est,
            sensor_frame=sensor_frame,
            world_frame=world_frame,
            gravity=settings.preprocess.gravity,
            sensor_in_body=sensor_in_body,
        ),
        '.json': json.dumps(as_json) + '\n',
    }
