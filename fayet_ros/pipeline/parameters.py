"""The parameters of ``fayet_node`` (the live settings of the table,
:mod:`fayet_ros.pipeline.settings_table`) and the settings of the pipeline and the node their
values make (ROS-free; :mod:`fayet_ros.ros.node` turns each entry into a
``rcl_interfaces/ParameterDescriptor``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.pipeline.config import PipelineSettings, estimate_bias
from fayet_ros.pipeline.contact import CONTACT_FILTERS
from fayet_ros.pipeline.prior_files import build_prior
from fayet_ros.pipeline.saving import confine, resolve_output_dir
from fayet_ros.pipeline.settings_table import DEFAULT, SETTINGS, Param, time_offset_of
from fayet_ros.preprocess.preprocessor import PreprocessSettings

__all__ = ['POSE_SOURCES', 'PARAMETERS', 'NodeSettings', 'node_usage', 'settings_from']


@dataclass(frozen=True)
class NodeSettings:
    """Settings of the node itself (the pipeline's are :class:`PipelineSettings`).

    - ``body_frame``: the body frame B: header.frame_id of the published estimate, and with
      poses from joint states the link whose pose is computed; '' = the wrench messages'
      header.frame_id (the sensor's frame; ``body`` while none is known)
    - ``pose_source``: ``pose`` (the ``pose`` topic) or ``joint_states`` (forward kinematics
      of the ``joint_states`` topic with the URDF of ``urdf_file``, or when that is '', of the
      ``robot_description`` topic)
    - ``base_frame``: the world frame W of the forward kinematics; '' = the URDF's root link
    - ``flush_after``: idle time [s, wall clock] after which the stream end is flushed;
      0 = never
    - ``max_condition``: condition number of the normal matrix above which diagnostics warn
    - ``output_dir``: the folder ``~/save`` writes into, absolute, fixed at start-up
      (:func:`fayet_ros.pipeline.saving.resolve_output_dir`); ``save_path``: where in it (a prefix;
      '' = named after the state file or the node: :func:`fayet_ros.pipeline.saving.save_prefix`);
      ``link_name``: the URDF link it writes
    - ``max_description_size``: bytes of a serialized robot_description above which it is
      refused unread; ``max_message_size``: likewise for a pose, wrench or joint state message
    - ``contact_filter``, ``contact_delay`` [s]: how ``~/contact_wrench`` is computed
      (:mod:`fayet_ros.pipeline.contact`)
    """

    body_frame: str = DEFAULT['body_frame']
    flush_after: float = DEFAULT['flush_after']
    max_condition: float = DEFAULT['max_condition']
    pose_source: str = DEFAULT['pose_source']
    urdf_file: str = DEFAULT['urdf_file']
    base_frame: str = DEFAULT['base_frame']
    save_path: str = DEFAULT['save_path']
    output_dir: str = DEFAULT['output_dir']
    link_name: str = DEFAULT['link_name']
    max_description_size: int = DEFAULT['max_description_size']
    max_message_size: int = DEFAULT['max_message_size']
    contact_filter: str = DEFAULT['contact_filter']
    contact_delay: float = DEFAULT['contact_delay']

    def __post_init__(self) -> None:
        if self.pose_source not in POSE_SOURCES:
            raise ValueError(
                f'Expected pose_source {" or ".join(map(repr, POSE_SOURCES))}, got '
                f'{self.pose_source!r}.'
            )
        if self.pose_source == 'pose' and (self.urdf_file or self.base_frame):
            raise ValueError(
                "Expected pose_source 'joint_states' with urdf_file or base_frame (they are "
                "the robot's), got pose_source 'pose'."
            )
        if not (self.flush_after >= 0 and math.isfinite(self.flush_after)):
            raise ValueError(f'Expected flush_after >= 0 s, got {self.flush_after}.')
        if self.contact_filter not in CONTACT_FILTERS:
            raise ValueError(
                f'Expected contact_filter {" or ".join(map(repr, CONTACT_FILTERS))}, got '
                f'{self.contact_filter!r}.'
            )
        if not (0 <= self.contact_delay <= 1):
            raise ValueError(f'Expected contact_delay in [0, 1] s, got {self.contact_delay}.')
        if not self.max_condition >= 1:
            raise ValueError(f'Expected max_condition >= 1, got {self.max_condition}.')
        if self.save_path and self.output_dir:
            confine(self.save_path, self.output_dir)  # SaveError: not in output_dir


#: Where the node takes the body pose from.
POSE_SOURCES = ('pose', 'joint_states')

#: name: (default, description) of every parameter of the node, in the table's order
PARAMETERS: dict[str, tuple[Any, Param]] = {
    s.name: (s.default, s.param) for s in SETTINGS if s.scope != 'offline'
}


def _number(values: dict[str, Any], name: str) -> float:
    """A float parameter: integers are accepted (YAML ``2`` for 2.0), other types refused."""
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f'Expected {name} to be a number, got type {type(value).__name__}.')
    return float(value)


def _sign(value: Any) -> tuple[float, bool]:
    """(wrench_sign, auto) of the parameter wrench_sign: 'auto', 1 or -1."""
    if isinstance(value, str) and value.strip() == 'auto':
        return 1.0, True
    try:
        sign = float(value)
    except (TypeError, ValueError):
        sign = 0.0
    if isinstance(value, bool) or sign not in (1.0, -1.0):
        raise ValueError(f"Expected wrench_sign 'auto', 1 or -1, got {value!r}.")
    return sign, False


def _six(values: dict[str, Any], name: str) -> list[float] | None:
    """A bound of six numbers (None: all zeros, no bound); TypeError for anything else."""
    six = values[name]
    if isinstance(six, (str, bytes)) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in six
    ):
        raise TypeError(f'Expected {name} as 6 numbers, got {six!r}.')
    return [float(v) for v in six] if any(six) else None


def settings_from(
    values: dict[str, Any], *, output_dir: str | None = None
) -> tuple[PipelineSettings, NodeSettings]:
    """The pipeline's and the node's settings from parameter values; ValueError (or
    TypeError) says what is wrong. ``output_dir``: the folder fixed at start-up (None: at
    start-up, resolved from the values)."""
    gravity = values['gravity']
    if isinstance(gravity, (str, bytes)) or not all(
        isinstance(g, (int, float)) and not isinstance(g, bool) for g in gravity
    ):
        raise TypeError(f'Expected gravity as 3 numbers, got {gravity!r}.')
    sign, auto_sign = _sign(values['wrench_sign'])
    auto_offset, offset = time_offset_of(values['time_offset'])
    pre = PreprocessSettings(
        wrench_frame=str(values['wrench_frame']),
        wrench_sign=sign,
        gravity=tuple(float(g) for g in gravity),  # type: ignore[arg-type]  # checked there
        cutoff=_number(values, 'cutoff'),
        stencil=int(values['stencil']),
        max_gap=_number(values, 'max_gap'),
        latency=_number(values, 'latency'),
        jump=_number(values, 'jump'),
        spike_gate=_number(values, 'spike_gate'),
    )
    box, ellipsoid = _six(values, 'bounding_box'), _six(values, 'bounding_ellipsoid')
    prior = build_prior(
        bounding_box=box,
        bounding_ellipsoid=ellipsoid,
        shape_file=str(values['shape_file']),
        prior_file=str(values['prior_file']),
        prior_weight=values['prior_weight'],
    )
    pipeline = PipelineSettings(
        preprocess=pre,
        estimator=EstimatorSettings(
            half_life=_number(values, 'half_life'),
            bias=estimate_bias(str(values['bias']), pre.wrench_frame),
            lag=auto_offset,
            prior=prior,
        ),
        time_offset=offset,
        window=_number(values, 'window'),
        min_duration=_number(values, 'min_duration'),
        state_file=str(values['state_file']),
        state_period=_number(values, 'state_period'),
        auto_sign=auto_sign,
        on_change=str(values['on_change']),
    )
    node = NodeSettings(
        body_frame=str(values['body_frame']),
        pose_source=str(values['pose_source']),
        urdf_file=str(values['urdf_file']),
        base_frame=str(values['base_frame']),
        flush_after=_number(values, 'flush_after'),
        max_condition=_number(values, 'max_condition'),
        save_path=str(values['save_path']),
        output_dir=output_dir
        if output_dir is not None
        else resolve_output_dir(
            str(values['output_dir']),
            save_path=str(values['save_path']),
            state_file=str(values['state_file']),
        ),
        link_name=str(values['link_name']) or 'payload',
        max_description_size=int(values['max_description_size']),
        max_message_size=int(values['max_message_size']),
        contact_filter=str(values['contact_filter']),
        contact_delay=_number(values, 'contact_delay'),
    )
    return pipeline, node


_USAGE = """usage: fayet_node [--ros-args -r pose:=TOPIC -r wrench:=TOPIC -p NAME:=VALUE ...]

Live identification of a payload's mass, centre of mass and inertia from PoseStamped
(pose) and WrenchStamped (wrench) topics, or with -p pose_source:=joint_states from
JointState (joint_states) and the URDF (robot_description or -p urdf_file:=FILE); publishes
inertia, ~/pseudo_inertia, ~/bias, ~/markers, ~/contact_wrench and /diagnostics, and offers
~/reset and ~/save. Parameters:
"""


def node_usage() -> str:
    """``fayet_node --help``: what it does and each parameter with its default."""
    lines = [_USAGE]
    for name, (default, descriptor) in PARAMETERS.items():
        lines.append(f'  {name} (default {default!r}): {descriptor.description}')
    return '\n'.join(lines)
