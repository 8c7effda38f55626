"""The parameters of ``fayet_node``: names, defaults, descriptions, ranges, and the settings
of the pipeline and the node they make (ROS-free data; :mod:`fayet_ros.ros.node` turns each
entry into a ``rcl_interfaces/ParameterDescriptor``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from fayet_ros.core.estimator import EstimatorSettings
from fayet_ros.pipeline.config import PipelineSettings, estimate_bias
from fayet_ros.pipeline.prior_files import build_prior
from fayet_ros.pipeline.saving import confine, resolve_output_dir
from fayet_ros.preprocess.preprocessor import PreprocessSettings

__all__ = ['Param', 'POSE_SOURCES', 'PARAMETERS', 'NodeSettings', 'settings_from']


@dataclass(frozen=True)
class Param:
    """How a parameter is described: text, the range of a number (float: (from, to); int:
    (from, to, step)), other constraints in words, and whether it is read-only."""

    description: str
    float_range: tuple[float, float] | None = None
    int_range: tuple[int, int, int] | None = None
    constraints: str = ''
    read_only: bool = False

    @property
    def dynamic(self) -> bool:
        """Whether the parameter takes more than one type: a number where a float is
        expected (``window: 2`` in a YAML file is an integer), or 'auto' beside +1/-1."""
        return self.float_range is not None or 'auto' in self.constraints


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
    """

    body_frame: str = ''
    flush_after: float = 1.0
    max_condition: float = 1e3
    pose_source: str = 'pose'
    urdf_file: str = ''
    base_frame: str = ''
    save_path: str = ''
    output_dir: str = ''
    link_name: str = 'payload'
    max_description_size: int = 2_000_000
    max_message_size: int = 65_536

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
        if not self.max_condition >= 1:
            raise ValueError(f'Expected max_condition >= 1, got {self.max_condition}.')
        if self.save_path and self.output_dir:
            confine(self.save_path, self.output_dir)  # SaveError: not in output_dir


#: Where the node takes the body pose from.
POSE_SOURCES = ('pose', 'joint_states')

_CORE = PreprocessSettings()
_PIPELINE = PipelineSettings()
#: name: (default, description)
PARAMETERS: dict[str, tuple[Any, Param]] = {
    'wrench_frame': (
        _CORE.wrench_frame,
        Param(
            "Axes of the wrench: 'body' (a body-mounted F/T sensor) or 'world' (e.g. a force "
            'plate, moment transferred to the body origin). A change restarts the sums.',
            constraints="'body' or 'world'",
        ),
    ),
    'wrench_sign': (
        'auto',
        Param(
            "'auto': decided from the data (a negative mass is impossible); 1: the wrench is "
            'what acts on the body; -1: the sensor reports the reaction, the load on itself '
            '(the sign of most F/T sensors). A change restarts the sums.',
            constraints="'auto', 1 or -1",
        ),
    ),
    'bias': (
        'auto',
        Param(
            "The sensor's constant offset: 'estimate' it jointly with the inertia, 'zero' "
            "(the sensor is zeroed), or 'auto': estimate for body-frame wrenches, zero for "
            'world-frame ones. A change restarts the sums.',
            constraints="'auto', 'estimate' or 'zero'",
        ),
    ),
    'time_offset': (
        'auto',
        Param(
            'Seconds added to the wrench stamps to put them on the pose clock (a sensor whose '
            "stamps are 4 ms late: -0.004); 'auto': estimated from the data, and once "
            'identified and above 1 ms put on the stamps (the sums start again). A change '
            'restarts the sums.',
            constraints="'auto' or seconds",
        ),
    ),
    'on_change': (
        'reset',
        Param(
            'At a payload change (a grasp, a release, a tool change: the residual jumps and a '
            "new rigid body explains it): 'reset' starts a new estimate (m = 0 on inertia until "
            "it is identified), 'warn' logs it and goes on, 'off' does not test for one.",
            constraints="'reset', 'warn' or 'off'",
        ),
    ),
    'gravity': (
        list(_CORE.gravity),
        Param(
            'Gravitational acceleration in the world frame [m/s^2]. A change restarts the sums.',
            constraints='3 finite numbers',
        ),
    ),
    'window': (
        _PIPELINE.window,
        Param(
            'Seconds of data (header stamps) between two estimates; applies live.',
            float_range=(0.01, 3600.0),
        ),
    ),
    'half_life': (
        EstimatorSettings.half_life,
        Param(
            'Forgetting half-life [s of data] for slowly changing payloads; 0 = off (all data '
            'count the same). Applies live.',
            float_range=(0.0, 1e6),
            constraints='0, or > min_duration * ln 2',
        ),
    ),
    'min_duration': (
        _PIPELINE.min_duration,
        Param(
            'Seconds of data in the sums before the first estimate is published.',
            float_range=(0.0, 1e6),
        ),
    ),
    'cutoff': (
        _CORE.cutoff,
        Param(
            'Low-pass cut-off applied to both sides of the equation [Hz]; 0 = no filter. '
            'A change restarts the sums.',
            float_range=(0.0, 1000.0),
        ),
    ),
    'latency': (
        _CORE.latency,
        Param(
            'How long [s of data] messages are held so that late ones fall into order. '
            'A change restarts the sums.',
            float_range=(0.0, 10.0),
        ),
    ),
    'jump': (
        _CORE.jump,
        Param(
            'Stamps that step back by more than this [s] and stay back (a looped bag, a '
            'restarted clock) start a new stream; the sums are kept. A change restarts them.',
            float_range=(0.0, 1e6),
            constraints='> latency',
        ),
    ),
    'spike_gate': (
        _CORE.spike_gate,
        Param(
            'A wrench sample further than this many robust standard deviations from its '
            'neighbours is dropped as a spike; 0 = off. A change restarts the sums.',
            float_range=(0.0, 1e6),
            constraints='0, or >= 3',
        ),
    ),
    'stencil': (
        _CORE.stencil,
        Param(
            'Half-width of the finite-difference stencil of the accelerations. '
            'A change restarts the sums.',
            int_range=(2, 5, 1),
        ),
    ),
    'max_gap': (
        _CORE.max_gap,
        Param(
            'A pose or wrench interval longer than this [s] is a dropout (no derivative or '
            'wrench average across it). A change restarts the sums.',
            float_range=(1e-4, 10.0),
        ),
    ),
    'bounding_box': (
        [0.0] * 6,
        Param(
            'The box the mass lies in, body frame [m]: xmin, ymin, zmin, xmax, ymax, zmax; six '
            'zeros = none. Changes restart nothing but the solve.',
            constraints='6 numbers, min < max on each axis, or all 0',
        ),
    ),
    'shape_file': (
        '',
        Param(
            "A mesh or point cloud (PLY/STL/OBJ, body frame, m) the mass lies in; '' = none. "
            'Read at start-up (read-only: no file is read at the word of the network).',
            read_only=True,
        ),
    ),
    'prior_file': (
        '',
        Param(
            'A prior body: a closed mesh at uniform density (scaled to the identified mass), '
            "a URDF <inertial> (FILE.urdf or FILE.urdf#LINK) or an earlier run's JSON; '' = "
            'none. Read at start-up (read-only).',
            read_only=True,
        ),
    ),
    'prior_weight': (
        'auto',
        Param(
            "The prior body's weight relative to the data's noise: a number > 0, or 'auto' "
            '(chosen from the data by the evidence). Applies live.',
            constraints="'auto' or a number > 0",
        ),
    ),
    'body_frame': (
        NodeSettings.body_frame,
        Param(
            'The body frame B: header.frame_id of the published estimate and, with '
            "pose_source 'joint_states', the link whose pose forward kinematics computes "
            "(the wrench is moved into it from its own frame when they differ); '' = the "
            "wrench messages' header.frame_id. A change restarts the sums with joint states."
        ),
    ),
    'pose_source': (
        NodeSettings.pose_source,
        Param(
            "Where the body pose comes from: 'pose' (PoseStamped on pose) or 'joint_states' "
            '(sensor_msgs/JointState on joint_states, by forward kinematics of the URDF).',
            constraints="'pose' or 'joint_states'",
            read_only=True,
        ),
    ),
    'urdf_file': (
        NodeSettings.urdf_file,
        Param(
            "With pose_source 'joint_states': the robot's URDF file; '' = the URDF on "
            'robot_description (std_msgs/String, transient local, as robot_state_publisher '
            'offers it). Read-only.',
            read_only=True,
        ),
    ),
    'max_description_size': (
        NodeSettings.max_description_size,
        Param(
            'A robot_description larger than this (bytes, serialized: the URDF and 9) is '
            'refused unread. Read-only.',
            int_range=(1_000, 1_000_000_000, 1),
            read_only=True,
        ),
    ),
    'base_frame': (
        NodeSettings.base_frame,
        Param(
            "With pose_source 'joint_states': the world frame W (a link of the URDF, fixed "
            "in the world); '' = the URDF's root link. A change restarts the sums.",
        ),
    ),
    'flush_after': (
        NodeSettings.flush_after,
        Param(
            'When no message has arrived for this long [s, wall clock], process the data to '
            'their end (the end of a bag); 0 = never.',
            float_range=(0.0, 3600.0),
        ),
    ),
    'max_condition': (
        NodeSettings.max_condition,
        Param(
            'Diagnostics warn when the condition number of the normal matrix exceeds this '
            '(poor excitation).',
            float_range=(1.0, 1e300),
        ),
    ),
    'state_file': (
        _PIPELINE.state_file,
        Param(
            "Path of the file the running sums are saved to and resumed from; '' = none. "
            'The folder must exist. Read-only.',
            read_only=True,
        ),
    ),
    'state_period': (
        _PIPELINE.state_period,
        Param(
            'Seconds of data between two saves of the state file, to the nearest window (a '
            'kill -9 loses at most this plus the latency); 0 = every window. Applies live.',
            float_range=(0.0, 1e6),
        ),
    ),
    'output_dir': (
        '',
        Param(
            "The folder ~/save writes into; '' = the folder of save_path when that is "
            'absolute, else of state_file, else $ROS_HOME/fayet_ros ($ROS_HOME default '
            '~/.ros). Read-only.',
            read_only=True,
        ),
    ),
    'save_path': (
        '',
        Param(
            'Where ~/save writes the estimate: <save_path>.urdf, .yaml (ros2_control) and '
            ".json, in output_dir (relative: to it); '' = <output_dir>/<state_file's name "
            'without .npz>, or without a state file <output_dir>/<node name>. A path outside '
            'output_dir (symlinks resolved) is refused.',
        ),
    ),
    'link_name': (
        'payload',
        Param('The <link> name of the URDF that ~/save writes.'),
    ),
    'queue_depth': (
        5000,
        Param(
            'Subscription queue depth (messages) of pose and wrench. Read-only.',
            int_range=(10, 1_000_000, 1),
            read_only=True,
        ),
    ),
    'max_message_size': (
        NodeSettings.max_message_size,
        Param(
            'A pose, wrench or joint state message larger than this (bytes, serialized) is '
            'dropped undecoded and counted (rejected: *_too_large). Read-only.',
            int_range=(256, 1_000_000_000, 1),
            read_only=True,
        ),
    ),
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


def _offset(value: Any) -> tuple[bool, float]:
    """(estimated, the offset to apply [s]) of the parameter time_offset: 'auto' or seconds."""
    if isinstance(value, str) and value.strip() == 'auto':
        return True, 0.0
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) < 1.0:
        raise ValueError(f"Expected time_offset 'auto' or seconds below 1 in size, got {value!r}.")
    return False, float(value)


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
    auto_offset, offset = _offset(values['time_offset'])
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
    box = values['bounding_box']
    if isinstance(box, (str, bytes)) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in box
    ):
        raise TypeError(f'Expected bounding_box as 6 numbers, got {box!r}.')
    prior = build_prior(
        bounding_box=None if not any(box) else [float(v) for v in box],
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
    )
    return pipeline, node
