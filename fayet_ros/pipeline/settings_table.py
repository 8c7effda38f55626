"""The one table of the pipeline's settings: each setting's name, type, default, range, help
and scope (``offline``: an option of ``fayet_identify`` and ``fayet_fleet``; ``live``: a
parameter of ``fayet_node``; ``both``). The node's parameters
(:data:`fayet_ros.pipeline.parameters.PARAMETERS`), the command-line options
(:func:`fayet_ros.cli.options.add_pipeline_options`), ``config/fayet_node.yaml`` and the
README's table of settings are made from it (``scripts/settings_table.py`` writes the last
two; a test fails when they drift). It imports neither numpy nor the pipeline, so that
``fayet_identify --help`` builds its parser from it at once: the defaults are written out here,
and ``test_settings_table`` checks them against the settings classes that use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ['Param', 'Option', 'Setting', 'SETTINGS', 'SCOPES', 'DEFAULT', 'time_offset_of']

SCOPES = ('offline', 'live', 'both')
_SAME = object()  # Option.default: the setting's own


@dataclass(frozen=True)
class Param:
    """How a node parameter is described: text, the range of a number (float: (from, to);
    int: (from, to, step)), other constraints in words, and whether it is read-only."""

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
class Option:
    """The setting on the command line: its flag, and what differs from the setting (help
    when the option takes other words than the parameter, argparse's default, choices)."""

    flag: str
    help: str = ''  # '' = the setting's help
    metavar: str | tuple[str, ...] | None = None
    choices: tuple[str, ...] | None = None
    default: Any = _SAME
    flag_only: bool = False  # store_true
    group: str = ''  # '' (the pipeline), 'body' (what is known of it), 'robot' (pose source)

    def default_of(self, setting: Setting) -> Any:
        return setting.default if self.default is _SAME else self.default


@dataclass(frozen=True)
class Setting:
    """One setting. ``type``: bool, int, float, str, float[N] or 'auto/float'; ``help`` says
    what it means, ``live`` what a change does to a running node (appended to the node's
    description); ``summary``: its line in the README's table."""

    name: str
    type: str
    default: Any
    help: str
    summary: str
    scope: str = 'both'
    live: str = ''
    float_range: tuple[float, float] | None = None
    int_range: tuple[int, int, int] | None = None
    constraints: str = ''
    read_only: bool = False
    option: Option | None = None

    def __post_init__(self) -> None:
        if self.scope not in SCOPES:
            raise ValueError(f'Expected scope in {SCOPES}, got {self.scope!r} ({self.name}).')
        if (self.option is None) != (self.scope == 'live'):
            raise ValueError(f'Expected an option exactly when not live-only ({self.name}).')

    @property
    def param(self) -> Param:
        """The node parameter's description."""
        return Param(
            f'{self.help} {self.live}'.strip(),
            float_range=self.float_range,
            int_range=self.int_range,
            constraints=self.constraints,
            read_only=self.read_only,
        )


_RESTARTS = 'A change restarts the sums.'

SETTINGS: tuple[Setting, ...] = (
    Setting(
        'pose_topic', 'str', None,
        'PoseStamped topic (default: the only one in the bag)',
        'the pose topic; live: remap `pose`',
        scope='offline', option=Option('--pose-topic'),
    ),
    Setting(
        'wrench_topic', 'str', None,
        'WrenchStamped topic (default: the only one)',
        'the wrench topic; live: remap `wrench`',
        scope='offline', option=Option('--wrench-topic'),
    ),
    Setting(
        'wrench_frame', 'str', 'body',
        "Axes of the wrench: 'body' (a body-mounted F/T sensor) or 'world' (e.g. a force "
        'plate, moment transferred to the body origin).',
        '`body` or `world`',
        live=_RESTARTS, constraints="'body' or 'world'",
        option=Option(
            '--wrench-frame', choices=('body', 'world'),
            help='axes of the wrench: body (F/T sensor, default) or world (force plate)',
        ),
    ),
    Setting(
        'wrench_sign', 'str', 'auto',
        "'auto': decided from the data (a negative mass is impossible); 1: the wrench is "
        'what acts on the body; -1: the sensor reports the reaction, the load on itself '
        '(the sign of most F/T sensors).',
        '`auto`, `1` (the wrench on the body) or `-1` (the reaction); offline `auto`, `body`, '
        '`reaction`',
        live=_RESTARTS, constraints="'auto', 1 or -1",
        option=Option(
            '--wrench-sign', choices=('auto', 'body', 'reaction'),
            help='body: the wrench is what acts on the body; reaction: the sensor reports the '
            'load on itself (most F/T sensors); auto (default): decided from the data (a '
            'negative mass is impossible)',
        ),
    ),
    Setting(
        'reaction', 'bool', False,
        'the same as --wrench-sign reaction',
        'the same as `--wrench-sign reaction`',
        scope='offline', option=Option('--reaction', flag_only=True),
    ),
    Setting(
        'bias', 'str', 'auto',
        "The sensor's constant offset: 'estimate' it jointly with the inertia, 'zero' "
        "(the sensor is zeroed), or 'auto': estimate for body-frame wrenches, zero for "
        'world-frame ones.',
        '`auto` (estimate for body-frame wrenches, zero for world-frame), `estimate`, `zero`',
        live=_RESTARTS, constraints="'auto', 'estimate' or 'zero'",
        option=Option(
            '--bias', choices=('auto', 'estimate', 'zero'),
            help="the sensor's constant offset: estimate it jointly with the inertia, or zero "
            '(default auto: estimate for body-frame wrenches, zero for world-frame ones)',
        ),
    ),
    Setting(
        'time_offset', 'auto/float', 'auto',
        'Seconds added to the wrench stamps to put them on the pose clock (a sensor whose '
        "stamps are 4 ms late: -0.004); 'auto': estimated from the data, and once "
        'identified and above 1 ms put on the stamps (the sums start again).',
        '`auto` or seconds added to the wrench stamps; auto: once identified and above 1 ms '
        'it is put on the stamps (the sums start again)',
        live=_RESTARTS, constraints="'auto' or seconds",
        option=Option(
            '--time-offset', metavar='S|auto',
            help='seconds added to the wrench stamps to put them on the pose clock (a sensor '
            'whose stamps are 4 ms late: -0.004); auto (default): estimated from the data',
        ),
    ),
    Setting(
        'on_change', 'str', 'reset',
        'At a payload change (a grasp, a release, a tool change: the residual jumps and a '
        "new rigid body explains it): 'reset' starts a new estimate (m = 0 on inertia until "
        "it is identified), 'warn' logs it and goes on, 'off' does not test for one.",
        'at a payload change: `reset` (a new estimate, m = 0 until identified), `warn`, `off`; '
        'offline: `--segments`',
        scope='live', constraints="'reset', 'warn' or 'off'",
    ),
    Setting(
        'contact_filter', 'str', 'causal',
        "How ~/contact_wrench is computed: 'causal' publishes one per input wrench from its "
        'callback (the gravity part from the newest pose, the accelerations from a causal '
        "fit lagging contact_delay); 'smoothed' publishes the low-passed residual of the "
        'filtered samples, about a second later, in bursts (less noise, no lag).',
        '`causal` (one per input wrench, at once) or `smoothed` (low-passed, a second late)',
        scope='live', live='Applies live.', constraints="'causal' or 'smoothed'",
    ),
    Setting(
        'contact_delay', 'float', 0.005,
        'Delay [s] of the causal fit of the accelerations in ~/contact_wrench (contact_filter '
        'causal): longer averages out more pose noise and lags more.',
        "delay of `causal` contact wrench's accelerations [s]",
        scope='live', live='Applies live.', float_range=(0.0, 1.0),
    ),
    Setting(
        'gravity', 'float[3]', [0.0, 0.0, -9.81],
        'Gravitational acceleration in the world frame [m/s^2].',
        'in W [m/s^2]',
        live=_RESTARTS, constraints='3 finite numbers',
        option=Option(
            '--gravity', metavar=('GX', 'GY', 'GZ'), default=None,
            help='gravitational acceleration in the world frame (default 0 0 -9.81)',
        ),
    ),
    Setting(
        'window', 'float', 1.0,
        'Seconds of data (header stamps) between two estimates; applies live.',
        'data time between two estimates [s]',
        scope='live', float_range=(0.01, 3600.0),
    ),
    Setting(
        'half_life', 'float', 0.0,
        'Forgetting half-life [s of data] for slowly changing payloads; 0 = off (all data '
        'count the same).',
        'forgetting for slowly changing payloads [s of data]; 0 = off',
        scope='live', live='Applies live.', float_range=(0.0, 1e6),
        constraints='0, or > min_duration * ln 2',
    ),
    Setting(
        'min_duration', 'float', 3.0,
        'Seconds of data in the sums before the first estimate is published.',
        'data before the first estimate [s]',
        scope='live', float_range=(0.0, 1e6),
    ),
    Setting(
        'cutoff', 'float', 4.0,
        'Low-pass cut-off applied to both sides of the equation [Hz]; 0 = no filter.',
        'the low-pass [Hz]; 0 = off',
        live=_RESTARTS, float_range=(0.0, 1000.0),
        option=Option(
            '--cutoff', metavar='HZ',
            help='low-pass cutoff in Hz applied to both sides of the equation '
            '(default 4; 0 = off, for noise-free data); finite, at most 0.4 x the pose rate '
            '(80 Hz for 200 Hz poses); the filter spans about 3.6 / HZ s of poses, which an '
            'unbroken run of the recording must exceed',
        ),
    ),
    Setting(
        'latency', 'float', 0.5,
        'How long [s of data] messages are held so that late ones fall into order.',
        'how long messages are held to fall into order [s]',
        scope='live', live=_RESTARTS, float_range=(0.0, 10.0),
    ),
    Setting(
        'jump', 'float', 1.0,
        'Stamps that step back by more than this [s] and stay back (a looped bag, a '
        'restarted clock) start a new stream; the sums are kept.',
        'a step back in time longer than this starts a new stream [s]',
        scope='live', live='A change restarts them.', float_range=(0.0, 1e6),
        constraints='> latency',
    ),
    Setting(
        'spike_gate', 'float', 8.0,
        'A wrench sample further than this many robust standard deviations from its '
        'neighbours is dropped as a spike; 0 = off.',
        'robust σ of the wrench spike gate; 0 = off',
        live=_RESTARTS, float_range=(0.0, 1e6), constraints='0, or >= 3',
        option=Option('--spike-gate', metavar='SIGMA'),
    ),
    Setting(
        'stencil', 'int', 3,
        'Half-width of the finite-difference stencil of the accelerations.',
        'half-width of the derivative stencil',
        live=_RESTARTS, int_range=(2, 5, 1),
        option=Option('--stencil', metavar='S'),
    ),
    Setting(
        'max_gap', 'float', 0.05,
        'A pose or wrench interval longer than this [s] is a dropout (no derivative or '
        'wrench average across it).',
        'a longer interval is a dropout [s]',
        live=_RESTARTS, float_range=(1e-4, 10.0),
        option=Option('--max-gap', metavar='S'),
    ),
    Setting(
        'bounding_box', 'float[6]', [0.0] * 6,
        'The box the mass lies in, body frame [m]: xmin, ymin, zmin, xmax, ymax, zmax; six '
        'zeros = none.',
        'body frame, m; six zeros: none ([priors](#what-is-known-of-the-body-bounds-and-a-prior))',
        live='Changes restart nothing but the solve.',
        constraints='6 numbers, min < max on each axis, or all 0',
        option=Option(
            '--bounding-box', metavar=('XMIN', 'YMIN', 'ZMIN', 'XMAX', 'YMAX', 'ZMAX'),
            default=None, group='body', help='the mass lies in this box',
        ),
    ),
    Setting(
        'bounding_ellipsoid', 'float[6]', [0.0] * 6,
        'The axis-aligned ellipsoid the mass lies in, body frame [m]: centre cx, cy, cz and '
        'semi-axes ax, ay, az; six zeros = none.',
        'body frame, m; six zeros: none',
        live='Changes restart nothing but the solve.',
        constraints='6 numbers, semi-axes > 0, or all 0',
        option=Option(
            '--bounding-ellipsoid', metavar=('CX', 'CY', 'CZ', 'AX', 'AY', 'AZ'),
            default=None, group='body',
            help='the mass lies in this axis-aligned ellipsoid (centre, semi-axes)',
        ),
    ),
    Setting(
        'shape_file', 'str', '',
        "A mesh or point cloud (PLY/STL/OBJ, body frame, m) the mass lies in; '' = none.",
        'a mesh / point cloud the mass lies in',
        live='Read at start-up (read-only: no file is read at the word of the network).',
        read_only=True,
        option=Option(
            '--shape', metavar='FILE', default=None, group='body',
            help='the mass lies in this mesh or point cloud (PLY/STL/OBJ): in its minimum '
            'bounding ellipsoid and its bounding box',
        ),
    ),
    Setting(
        'prior_file', 'str', '',
        'A prior body: a closed mesh at uniform density (scaled to the identified mass), '
        "a URDF <inertial> (FILE.urdf or FILE.urdf#LINK) or an earlier run's JSON; '' = "
        'none.',
        "a prior body: a mesh, a URDF `<inertial>` or an earlier run's JSON",
        live='Read at start-up (read-only).', read_only=True,
        option=Option(
            '--prior', metavar='FILE', default=None, group='body',
            help='a prior body: a closed mesh (PLY/STL/OBJ) at uniform density, scaled to the '
            'identified mass; a URDF <inertial> (FILE.urdf or FILE.urdf#LINK); or the JSON of '
            'an earlier run',
        ),
    ),
    Setting(
        'prior_weight', 'auto/float', 'auto',
        "The prior body's weight relative to the data's noise: a number > 0, or 'auto' "
        '(chosen from the data by the evidence).',
        '`auto` or a number > 0',
        live='Applies live.', constraints="'auto' or a number > 0",
        option=Option(
            '--prior-weight', metavar='W|auto', group='body',
            help="the prior body's weight relative to the data's noise (W > 0; auto, default: "
            'chosen from the data by the evidence)',
        ),
    ),
    Setting(
        'body_frame', 'str', '',
        'The body frame B: header.frame_id of the published estimate and, with '
        "pose_source 'joint_states', the link whose pose forward kinematics computes "
        "(the wrench is moved into it from its own frame when they differ); '' = the "
        "wrench messages' header.frame_id.",
        "B: the frame of the estimate, with joint states the link whose pose is computed; '' "
        "= the wrench's header.frame_id (`body` while none is known)",
        live='A change restarts the sums with joint states.',
        option=Option(
            '--body-frame', metavar='F', default=None, group='robot',
            help="body frame B (default: the wrench messages' header.frame_id)",
        ),
    ),
    Setting(
        'pose_source', 'str', 'pose',
        "Where the body pose comes from: 'pose' (PoseStamped on pose) or 'joint_states' "
        '(sensor_msgs/JointState on joint_states, by forward kinematics of the URDF).',
        '`pose` or `joint_states` (read-only); offline: `--joint-states TOPIC` or `--tf`',
        scope='live', constraints="'pose' or 'joint_states'", read_only=True,
    ),
    Setting(
        'joint_states', 'str', None,
        'JointState topic: the pose by forward kinematics of the URDF',
        'the JointState topic: poses by forward kinematics; live: `pose_source`',
        scope='offline',
        option=Option('--joint-states', metavar='TOPIC', group='robot'),
    ),
    Setting(
        'urdf_file', 'str', '',
        "With pose_source 'joint_states': the robot's URDF file; '' = the URDF on "
        'robot_description (std_msgs/String, transient local, as robot_state_publisher '
        'offers it).',
        "with joint states; '' = the `robot_description` topic (live) or the bag's "
        '`/robot_description` (read-only)',
        live='Read-only.', read_only=True,
        option=Option(
            '--urdf', metavar='FILE', default=None, group='robot',
            help="with --joint-states: the robot's URDF (default: the bag's /robot_description)",
        ),
    ),
    Setting(
        'tf', 'bool', False,
        "the pose from the bag's /tf and /tf_static",
        "poses from the bag's `/tf` and `/tf_static`",
        scope='offline', option=Option('--tf', flag_only=True, group='robot'),
    ),
    Setting(
        'max_description_size', 'int', 2_000_000,
        'A robot_description larger than this (bytes, serialized: the URDF and 9) is '
        'refused unread.',
        'bytes of a `robot_description` (serialized) above which it is refused unread '
        '(read-only)',
        scope='live', live='Read-only.', int_range=(1_000, 1_000_000_000, 1), read_only=True,
    ),
    Setting(
        'base_frame', 'str', '',
        "With pose_source 'joint_states': the world frame W (a link of the URDF, fixed "
        "in the world); '' = the URDF's root link.",
        "with joint states (or `--tf`): W; '' = the URDF's root (the TF tree's)",
        live=_RESTARTS,
        option=Option(
            '--base-frame', metavar='F', default=None, group='robot',
            help='world frame W (default: the URDF root link / the root of the TF tree)',
        ),
    ),
    Setting(
        'flush_after', 'float', 1.0,
        'When no message has arrived for this long [s, wall clock], process the data to '
        'their end (the end of a bag); 0 = never.',
        'wall-clock silence after which the stream is processed to its end, as offline [s]; '
        '0 = never',
        scope='live', float_range=(0.0, 3600.0),
    ),
    Setting(
        'max_condition', 'float', 1e3,
        'Diagnostics warn when the condition number of the normal matrix exceeds this '
        '(poor excitation).',
        'diagnostics warn above this condition number',
        scope='live', float_range=(1.0, 1e300),
    ),
    Setting(
        'state_file', 'str', '',
        "Path of the file the running sums are saved to and resumed from; '' = none. "
        'The folder must exist.',
        "the running sums' file; '' = off (read-only)",
        scope='live', live='Read-only.', read_only=True,
    ),
    Setting(
        'state_period', 'float', 0.0,
        'Seconds of data between two saves of the state file, to the nearest window (a '
        'kill -9 loses at most this plus the latency); 0 = every window.',
        's of data between saves; 0 = every window',
        scope='live', live='Applies live.', float_range=(0.0, 1e6),
    ),
    Setting(
        'output_dir', 'str', '',
        "The folder ~/save writes into; '' = the folder of save_path when that is "
        'absolute, else of state_file, else $ROS_HOME/fayet_ros ($ROS_HOME default '
        '~/.ros).',
        "the one folder `~/save` writes into; '' = the folder of an absolute `save_path`, "
        'else of `state_file`, else `$ROS_HOME/fayet_ros` (`~/.ros/fayet_ros`) (read-only)',
        scope='live', live='Read-only.', read_only=True,
    ),
    Setting(
        'save_path', 'str', '',
        'Where ~/save writes the estimate: <save_path>.urdf, .yaml (ros2_control) and '
        ".json, in output_dir (relative: to it); '' = <output_dir>/<state_file's name "
        'without .npz>, or without a state file <output_dir>/<node name>. A path outside '
        'output_dir (symlinks resolved) is refused.',
        "where in `output_dir` `~/save` writes `<save_path>.urdf`, `.yaml`, `.json`; '' = "
        "the state file's name or the node's; a path outside `output_dir` (symlinks "
        'resolved) is refused',
        scope='live',
    ),
    Setting(
        'link_name', 'str', 'payload',
        'The <link> name of the URDF that ~/save writes.',
        'the URDF link `~/save` writes (offline: `--link-name`)',
        scope='live',
    ),
    Setting(
        'queue_depth', 'int', 5000,
        'Subscription queue depth (messages) of pose and wrench.',
        'subscription depth (read-only)',
        scope='live', live='Read-only.', int_range=(10, 1_000_000, 1), read_only=True,
    ),
    Setting(
        'max_message_size', 'int', 65_536,
        'A pose, wrench or joint state message larger than this (bytes, serialized) is '
        'dropped undecoded and counted (rejected: *_too_large).',
        'bytes of a pose, wrench or joint state message above which it is dropped (read-only)',
        scope='live', live='Read-only.', int_range=(256, 1_000_000_000, 1), read_only=True,
    ),
)  # fmt: skip

#: name: the default of every setting
DEFAULT: dict[str, Any] = {s.name: s.default for s in SETTINGS}


def time_offset_of(value: Any) -> tuple[bool, float]:
    """(estimated, the offset to apply [s]) of ``time_offset``: 'auto' or seconds below 1 in
    size (a larger offset is a wrong clock, not a late sensor); ValueError otherwise."""
    if isinstance(value, str) and value.strip() == 'auto':
        return True, 0.0
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not abs(value) < 1.0:
        raise ValueError(f"Expected time_offset 'auto' or seconds below 1 in size, got {value!r}.")
    return False, float(value)
