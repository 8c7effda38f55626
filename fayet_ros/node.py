"""``fayet_node``: live identification of a payload's inertia from pose and wrench topics.

The node is a thin rclpy adapter around the ROS-free core: its subscription callbacks only
store the serialized messages; every ``window`` seconds of data (header-stamp time) it turns
them into arrays, pushes them into one :class:`fayet_ros.kinematics.Preprocessor`, adds the
filtered samples to one :class:`fayet_ros.estimator.Estimator`, re-solves H by warm-started
conjugate gradients (under H > 0) and publishes the estimate.

Words used at this edge (the core's symbols are defined in its modules):

- ``pose`` (topic, geometry_msgs/PoseStamped): pose of the body frame B in the world W
- ``wrench`` (topic, geometry_msgs/WrenchStamped): wrench applied to the body, about the
  origin of B, in B or W axes (parameter ``wrench_frame``); see DESIGN.md section 1
- ``inertia`` (topic, geometry_msgs/InertiaStamped): the estimate, mass [kg], centre of mass
  [m] in B and inertia tensor about the centre of mass in B axes [kg m^2]; published only
  while all three are identified (see withholding below)
- ``~/pseudo_inertia`` (std_msgs/Float64MultiArray): the Fayet matrix H, 4x4 row-major, of
  every estimate (the raw, physically consistent least-squares solution, identified or not)
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status ``fayet_node: identification``
- ``~/reset`` (std_srvs/Trigger): forget all data, the estimate and the state file (a new
  payload)
- window: seconds of data between two estimates, measured on the header stamps, so that a
  bag replayed at any rate gives the same windows
- data duration: seconds of data in the running sums (the estimator's time weights)
- latency: how long in data time a message is held so that late ones fall into order
- idle flush: when no message has arrived for ``flush_after`` seconds (wall time), the end
  of the stream is processed to its last sample (the core's ``finish``, as offline) and the
  next data start a new stream
- data clock: the median stamp of the newest 9 messages of a topic; the window grid follows
  it, so that a lone far-off stamp (garbage, a clock glitch) neither ends a window early nor
  moves the grid (the core itself rejects such a stamp as ``*_stamp_outlier``, and tells a
  real jump back in time, a looped bag, from it)

Identified, withheld: from 12 blocks of data on (``Estimator.uncertainty``, 1 s blocks) each
of mass, centre of mass and inertia is *identified* when its standard deviation is small
and no unexcited direction of the motion touches it. ``inertia`` carries all three in one
message that consumers (controllers, planners) take as the payload model, so it is
published only when all three are identified; a field is never filled with NaN, zeros or
noise. Slow, gravity-dominated motion identifies mass and centre of mass but not the
inertia: then ``inertia`` is withheld (a consumer keeps the last one it got: the topic is
latched), the status is WARN and says which parts are not identified and why (their
standard deviations, the unexcited directions), and the diagnostics carry the mass and
centre of mass with their standard deviations. ``~/pseudo_inertia`` is published for every
estimate, for tools that weigh it by the diagnostics themselves. The level is never ERROR
for problems of the data (they are counted by cause in the diagnostics).

Restart without loss: with ``state_file`` set, the running sums are saved atomically
(:meth:`fayet_ros.estimator.Estimator.save`) every ``state_period`` seconds of data, at
each idle flush and on a clean shutdown, together with the settings the sums depend on
(wrench_frame, wrench_sign, gravity, cutoff, stencil). At start a state file made with the
same settings is resumed (and its estimate published at once); a missing file starts
empty; a corrupt or incompatible one is never trusted: it is moved aside to
``<state_file>.rejected``, reported in the log and the diagnostics, and the node starts
empty. A kill -9 loses at most ``state_period`` plus ``latency`` seconds of data. ``~/reset``
and a change of a setting that restarts the sums delete the state file.

Input: both subscriptions are best-effort (which matches best-effort and reliable
publishers) and keep the last ``queue_depth`` messages, serialized (``raw``): they are
decoded with numpy once per window. rclpy's executor rebuilds its wait set for every message
it dispatches (about 0.3 ms: with a callback per message, at most 3-4 thousand messages per
second and half a core at 1.5 kHz); so a callback takes every message already queued on both
subscriptions (``take_message``), waits 10 ms for more and takes again. Measured with 1 kHz
wrench + 500 Hz pose: no message lost at 1x and 5x real time, 10 % and 24 % of a core.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import math
import os
import struct
import sys
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Inertia, InertiaStamped, PoseStamped, WrenchStamped
import numpy as np
from numpy.typing import NDArray
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger

from fayet_ros import cdr
from fayet_ros.estimator import Estimator, EstimatorSettings
from fayet_ros.inertia import check_consistency
from fayet_ros.kinematics import Preprocessor, PreprocessSettings, Samples
from fayet_ros.uncertainty import Uncertainty

__all__ = ['FayetNode', 'NodeSettings', 'decode_stamped', 'main']

NODE_NAME = 'fayet_node'
STATUS_NAME = 'fayet_node: identification'

_NS = 1_000_000_000
# Every raw message beyond this many in one input buffer forces a window (memory bound even
# when the stamps never reach the window's end, e.g. a bag looped with its old stamps).
_MAX_BUFFERED = 200_000
# The data clock of a topic is the median stamp of its newest this many messages: a lone
# far-off stamp (fewer than half of them) never becomes the clock
_CLOCK_SAMPLES = 9
_COALESCE = 0.01  # s to let input queue up after a wake-up, before taking it
_DIAGNOSTICS_PERIOD = 1.0  # s of wall time between diagnostics when no window completes
_IDLE_TICK = 0.1  # s of wall time between idle checks

# The parts of an estimate that are identified (or not) each on their own
_PARTS = ('mass', 'com', 'inertia')

# Repairs the core counts (Preprocessor.events), listed in the diagnostics even when 0
_EVENTS = ('time_jump_back', 'pose_interpolated', 'pose_quaternion_normalised')

# Parameters of the core's PreprocessSettings: a change restarts the sums
_RESTARTING = (
    'wrench_frame',
    'wrench_sign',
    'gravity',
    'cutoff',
    'stencil',
    'max_gap',
    'latency',
    'jump',
    'spike_gate',
)


@dataclass(frozen=True)
class NodeSettings:
    """Settings of the node itself (the core's settings are in their own dataclasses).

    - ``window``: seconds of data between two estimates (> 0)
    - ``min_duration``: seconds of data in the sums before the first estimate (>= 0)
    - ``body_frame``: header.frame_id of the published estimate (the body frame B)
    - ``flush_after``: idle time [s, wall clock] after which the stream end is flushed;
      0 = never
    - ``max_condition``: condition number of the normal matrix above which diagnostics warn
    - ``state_file``: path of the saved running sums; '' = none
    - ``state_period``: seconds of data between two saves of the state file; 0 = one window
    """

    window: float = 1.0
    min_duration: float = 3.0
    body_frame: str = 'body'
    flush_after: float = 1.0
    max_condition: float = 1e3
    state_file: str = ''
    state_period: float = 0.0

    def __post_init__(self) -> None:
        if not (self.window > 0 and math.isfinite(self.window)):
            raise ValueError(f'Expected window > 0 s, got {self.window}.')
        if not (self.min_duration >= 0 and math.isfinite(self.min_duration)):
            raise ValueError(f'Expected min_duration >= 0 s, got {self.min_duration}.')
        if not self.body_frame:
            raise ValueError("Expected a non-empty body_frame, got ''.")
        if not (self.flush_after >= 0 and math.isfinite(self.flush_after)):
            raise ValueError(f'Expected flush_after >= 0 s, got {self.flush_after}.')
        if not self.max_condition >= 1:
            raise ValueError(f'Expected max_condition >= 1, got {self.max_condition}.')
        if not (self.state_period >= 0 and math.isfinite(self.state_period)):
            raise ValueError(f'Expected state_period >= 0 s, got {self.state_period}.')

    @property
    def save_every(self) -> float:
        """Seconds of data between two saves of the state file."""
        return self.state_period if self.state_period > 0 else self.window


def _describe(
    description: str,
    *,
    float_range: tuple[float, float] | None = None,
    int_range: tuple[int, int, int] | None = None,
    constraints: str = '',
    read_only: bool = False,
) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(
        description=description, additional_constraints=constraints, read_only=read_only
    )
    if float_range is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float_range[0], to_value=float_range[1], step=0.0)
        ]
    if int_range is not None:
        descriptor.integer_range = [
            IntegerRange(from_value=int_range[0], to_value=int_range[1], step=int_range[2])
        ]
    return descriptor


_CORE = PreprocessSettings()
# name: (default, descriptor)
_PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    'wrench_frame': (
        _CORE.wrench_frame,
        _describe(
            "Axes of the wrench: 'body' (a body-mounted F/T sensor) or 'world' (e.g. a force "
            'plate, moment transferred to the body origin). A change restarts the sums.',
            constraints="'body' or 'world'",
        ),
    ),
    'wrench_sign': (
        int(_CORE.wrench_sign),
        _describe(
            '+1: the wrench is what acts on the body; -1: the sensor reports the reaction '
            '(what the body applies to it). A change restarts the sums.',
            int_range=(-1, 1, 2),
        ),
    ),
    'gravity': (
        list(_CORE.gravity),
        _describe(
            'Gravitational acceleration in the world frame [m/s^2]. A change restarts the sums.',
            constraints='3 finite numbers',
        ),
    ),
    'window': (
        NodeSettings.window,
        _describe(
            'Seconds of data (header stamps) between two estimates; applies live.',
            float_range=(0.01, 3600.0),
        ),
    ),
    'half_life': (
        EstimatorSettings.half_life,
        _describe(
            'Forgetting half-life [s of data] for slowly changing payloads; 0 = off (all data '
            'count the same). Applies live.',
            float_range=(0.0, 1e6),
            constraints='0, or > min_duration * ln 2',
        ),
    ),
    'min_duration': (
        NodeSettings.min_duration,
        _describe(
            'Seconds of data in the sums before the first estimate is published.',
            float_range=(0.0, 1e6),
        ),
    ),
    'cutoff': (
        _CORE.cutoff,
        _describe(
            'Low-pass cut-off applied to both sides of the equation [Hz]; 0 = no filter. '
            'A change restarts the sums.',
            float_range=(0.0, 1000.0),
        ),
    ),
    'latency': (
        _CORE.latency,
        _describe(
            'How long [s of data] messages are held so that late ones fall into order. '
            'A change restarts the sums.',
            float_range=(0.0, 10.0),
        ),
    ),
    'jump': (
        _CORE.jump,
        _describe(
            'Stamps that step back by more than this [s] and stay back (a looped bag, a '
            'restarted clock) start a new stream; the sums are kept. A change restarts them.',
            float_range=(0.0, 1e6),
            constraints='> latency',
        ),
    ),
    'spike_gate': (
        _CORE.spike_gate,
        _describe(
            'A wrench sample further than this many robust standard deviations from its '
            'neighbours is dropped as a spike; 0 = off. A change restarts the sums.',
            float_range=(0.0, 1e6),
            constraints='0, or >= 3',
        ),
    ),
    'stencil': (
        _CORE.stencil,
        _describe(
            'Half-width of the finite-difference stencil of the accelerations. '
            'A change restarts the sums.',
            int_range=(2, 5, 1),
        ),
    ),
    'max_gap': (
        _CORE.max_gap,
        _describe(
            'A pose or wrench interval longer than this [s] is a dropout (no derivative or '
            'wrench average across it). A change restarts the sums.',
            float_range=(1e-4, 10.0),
        ),
    ),
    'body_frame': (
        NodeSettings.body_frame,
        _describe('header.frame_id of the published estimate: the body frame B.'),
    ),
    'flush_after': (
        NodeSettings.flush_after,
        _describe(
            'When no message has arrived for this long [s, wall clock], process the data to '
            'their end (the end of a bag); 0 = never.',
            float_range=(0.0, 3600.0),
        ),
    ),
    'max_condition': (
        NodeSettings.max_condition,
        _describe(
            'Diagnostics warn when the condition number of the normal matrix exceeds this '
            '(poor excitation).',
            float_range=(1.0, 1e300),
        ),
    ),
    'state_file': (
        NodeSettings.state_file,
        _describe(
            "Path of the file the running sums are saved to and resumed from; '' = none. "
            'The folder must exist.',
            read_only=True,
        ),
    ),
    'state_period': (
        NodeSettings.state_period,
        _describe(
            'Seconds of data between two saves of the state file, to the nearest window (a '
            'kill -9 loses at most this plus the latency); 0 = every window. Applies live.',
            float_range=(0.0, 1e6),
        ),
    ),
    'queue_depth': (
        5000,
        _describe(
            'Subscription queue depth (messages) of pose and wrench.',
            int_range=(10, 1_000_000, 1),
            read_only=True,
        ),
    ),
}


def settings_from(
    values: dict[str, Any],
) -> tuple[PreprocessSettings, EstimatorSettings, NodeSettings]:
    """The three settings objects from parameter values; ValueError says what is wrong."""
    gravity = tuple(float(x) for x in values['gravity'])
    pre = PreprocessSettings(
        wrench_frame=str(values['wrench_frame']),
        wrench_sign=float(values['wrench_sign']),
        gravity=gravity,  # type: ignore[arg-type]  # checked by PreprocessSettings
        cutoff=float(values['cutoff']),
        stencil=int(values['stencil']),
        max_gap=float(values['max_gap']),
        latency=float(values['latency']),
        jump=float(values['jump']),
        spike_gate=float(values['spike_gate']),
    )
    est = EstimatorSettings(half_life=float(values['half_life']))
    node = NodeSettings(
        window=float(values['window']),
        min_duration=float(values['min_duration']),
        body_frame=str(values['body_frame']),
        flush_after=float(values['flush_after']),
        max_condition=float(values['max_condition']),
        state_file=str(values['state_file']),
        state_period=float(values['state_period']),
    )
    # with forgetting the sums hold at most half_life / ln 2 seconds of data
    if est.half_life > 0 and node.min_duration >= est.half_life / math.log(2):
        raise ValueError(
            f'Expected min_duration < half_life / ln 2 = {est.half_life / math.log(2):g} s '
            f'(the most data the forgetting keeps), got min_duration {node.min_duration:g} s '
            f'and half_life {est.half_life:g} s.'
        )
    return pre, est, node


def state_meta(pre: PreprocessSettings) -> dict[str, str]:
    """The settings the running sums depend on, as strings pinned in the state file (a file
    made with other values is refused)."""
    return {
        'wrench_frame': pre.wrench_frame,
        'wrench_sign': f'{pre.wrench_sign:+g}',
        'gravity': ' '.join(repr(float(g)) for g in pre.gravity),
        'cutoff': repr(float(pre.cutoff)),
        'stencil': str(int(pre.stencil)),
    }


# ---------------------------------------------------------------------------- messages


def decode_stamped(
    raws: list[bytes],
    nfloat: int,
    msg_type: type,
    values_of: Callable[[Any], list[float]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """Header stamps and float64 body of serialized stamped messages, many at once.

    ``raws`` are CDR-serialized messages whose body after the header is ``nfloat`` float64
    (PoseStamped: 7, WrenchStamped: 6). Little-endian XCDR1, the layout rmw_fastrtps uses, is
    decoded with numpy (offsets from the start of the buffer: 0 encapsulation 00 01, 4 int32
    stamp.sec, 8 uint32 stamp.nanosec, 12 uint32 s = len(frame_id) + 1, 16 frame_id and NUL,
    then the floats at 4 + 8 ceil((12 + s) / 8)); any other message is deserialized by rclpy.
    Returns stamps (n,) int ns, values (n, nfloat) and the number of messages that could not
    be decoded (left out).
    """
    n = len(raws)
    stamps, values, done, _ = cdr.decode_stamped(raws, nfloat)
    if n == 0:
        return stamps, values, 0
    for i in np.flatnonzero(~done).tolist():
        try:
            msg = deserialize_message(raws[i], msg_type)
            stamps[i] = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
            values[i] = values_of(msg)
            done[i] = True
        except Exception:  # noqa: B902 - any failure means: not a message of this type
            pass
    undecodable = int(n - done.sum())
    if undecodable:
        stamps, values = stamps[done], values[done]
    return stamps, values, undecodable


def _stamp_of(raw: bytes) -> int | None:
    """Header stamp [ns] of a serialized stamped message (CDR, either byte order)."""
    try:
        sec, nsec = struct.unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 4)
    except (IndexError, struct.error):
        return None
    return sec * _NS + nsec


def _time_msg(stamp_ns: int) -> Time:
    sec, nsec = divmod(int(stamp_ns), _NS)
    return Time(sec=int(sec), nanosec=int(nsec))


class _Inbox:
    """Serialized messages of one input topic, taken from the subscription in bulk."""

    def __init__(self, kind: str, nfloat: int, msg_type: type, values_of: Callable) -> None:
        self.kind = kind  # 'pose' or 'wrench': prefix of the rejection causes
        self.nfloat = nfloat
        self.msg_type = msg_type
        self.values_of = values_of
        self.raws: list[bytes] = []
        self.received = 0  # messages taken since the node started
        self.subscription: Any = None
        self._recent: list[int] = []  # stamps of the newest messages (the data clock)
        self._clocked = 0  # raws[:_clocked] are in _recent

    def add(self, raw: bytes) -> None:
        """Store one message (the one the executor took)."""
        self.raws.append(raw)
        self.received += 1

    def drain(self, limit: int) -> None:
        """Store every message already queued on the subscription (at most limit)."""
        raws = self.raws
        count = 0
        handle = self.subscription.handle
        with handle:
            while count < limit:
                taken = handle.take_message(self.msg_type, True)
                if taken is None:
                    break
                raws.append(taken[0])
                count += 1
        self.received += count

    def clock(self) -> int | None:
        """The data clock [ns]: median header stamp of the newest messages stored (arrival
        order; None before any). Fewer than half of them far off do not move it."""
        raws = self.raws
        new = raws[max(self._clocked, len(raws) - _CLOCK_SAMPLES) :]
        if new:
            stamps = [s for s in map(_stamp_of, new) if s is not None]
            self._recent = (self._recent + stamps)[-_CLOCK_SAMPLES:]
            self._clocked = len(raws)
        if not self._recent:
            return None
        return sorted(self._recent)[len(self._recent) // 2]

    def first(self) -> int | None:
        """Median header stamp of the oldest messages stored (None before any): where a
        stream starts, even when the first wake-up found a backlog."""
        stamps = [s for s in map(_stamp_of, self.raws[:_CLOCK_SAMPLES]) if s is not None]
        return sorted(stamps)[len(stamps) // 2] if stamps else None

    def reset_clock(self) -> None:
        """A new stream: the clock starts again from the next messages."""
        self._recent = []
        self._clocked = len(self.raws)

    def decode(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
        """Arrays of the stored messages (emptied)."""
        self.clock()  # the clock has seen every message before they go
        raws, self.raws = self.raws, []
        self._clocked = 0
        return decode_stamped(raws, self.nfloat, self.msg_type, self.values_of)

    def clear(self) -> None:
        """Forget stored messages and the clock."""
        self.raws.clear()
        self.reset_clock()


@dataclass
class _Window:
    """What happened in the last processed window (for diagnostics)."""

    pose_rate: float = float('nan')
    wrench_rate: float = float('nan')
    new_samples: int = 0
    processing_ms: float = float('nan')
    solve_ms: float = float('nan')


def _rate(stamps: NDArray[np.int64]) -> float:
    """Messages per second of header-stamp time [Hz]."""
    if stamps.size < 2:
        return float('nan')
    span = float(stamps.max() - stamps.min()) / _NS
    return (stamps.size - 1) / span if span > 0 else float('nan')


def _saved_stamp(path: str) -> int | None:
    """Stamp [ns] of the last sample in a state file: saved beside the sums as the meta
    ``last_sample`` (``Estimator.save`` stores meta ``k`` as the array ``meta_k``)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return int(str(f['meta_last_sample']))
    except Exception:  # noqa: B902 - a file without it: the stamp is unknown
        return None


def _vector(v: Any) -> str:
    return '[' + ', '.join(f'{float(x):.6g}' for x in v) + ']'


class FayetNode(Node):
    """The live identification node (see the module docstring for topics and words)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in _PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self._pre_settings, self._est_settings, self.settings = settings_from(self._values())
        self._state_path = self.settings.state_file
        if self._state_path:
            folder = os.path.dirname(os.path.abspath(self._state_path))
            if os.path.isdir(self._state_path) or not os.path.isdir(folder):
                what = 'a folder' if os.path.isdir(self._state_path) else f'no folder {folder}'
                raise ValueError(
                    'Expected state_file to be a file path in an existing folder, got '
                    f'{self._state_path!r} ({what}).'
                )
        self.preprocessor = Preprocessor(self._pre_settings)
        self.estimator = Estimator(self._est_settings)
        # uncertainty and excitation of the current estimate (None before the first solve)
        self.uncertainty: Uncertainty | None = None
        self._retired: Counter = Counter()  # rejections of preprocessors replaced since reset
        self._retired_events: Counter = Counter()
        self._node_rejected: Counter = Counter()  # rejections by the node itself
        self._window = _Window()
        self._windows = 0  # windows processed since reset
        self._flushes = 0
        self._published = 0  # estimates published on `inertia` since reset
        self._matrices = 0  # estimates published on ~/pseudo_inertia since reset
        self._anchor_ns: int | None = None  # window grid origin (data clock)
        self._window_end_ns: int | None = None
        self._sample_ns: int | None = None  # stamp of the latest estimator sample
        self._pending = False  # data pushed since the last flush
        self._last_message = time.monotonic()
        self._last_diagnostics = -math.inf
        # the state file: data [s] not saved yet, saves, what to say about it
        self._unsaved = 0.0
        self._saves = 0
        self._resumed = 'no'
        self._state_note = 'not saved yet' if self._state_path else 'off'
        self._state_problem = ''  # why the state file is not to be relied on ('' = none)

        depth = self.get_parameter('queue_depth').value
        qos_in = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self._pose = _Inbox('pose', 7, PoseStamped, cdr.pose_floats)
        self._wrench = _Inbox('wrench', 6, WrenchStamped, cdr.wrench_floats)
        self._drain_limit = depth
        self._pose.subscription = self.create_subscription(
            PoseStamped, 'pose', self._on_pose, qos_in, raw=True
        )
        self._wrench.subscription = self.create_subscription(
            WrenchStamped, 'wrench', self._on_wrench, qos_in, raw=True
        )
        # a subscriber that joins late still gets the recent estimates (newest last)
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._inertia_pub = self.create_publisher(InertiaStamped, 'inertia', latched)
        self._matrix_pub = self.create_publisher(Float64MultiArray, '~/pseudo_inertia', latched)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # idle checks run on the steady clock: a replayed bag that ends stops /clock too
        self.create_timer(_IDLE_TICK, self._on_idle, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'identifying from {self._pose.subscription.topic_name} and '
            f'{self._wrench.subscription.topic_name}: window {self.settings.window:g} s, '
            f'wrench in {self._pre_settings.wrench_frame} axes, estimates on '
            f'{self._inertia_pub.topic_name}'
        )
        if self._state_path:
            self._restore_state()

    # ------------------------------------------------------------------ parameters
    def _values(self, changes: list[Parameter] | None = None) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in _PARAMETERS}
        for p in changes or []:
            if p.name in values:
                values[p.name] = p.value
        return values

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        try:
            settings_from(self._values(changes))
        except (ValueError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, changes: list[Parameter]) -> None:
        pre, est, node = settings_from(self._values())
        self.settings = node
        self._est_settings = est
        self.estimator.settings = est
        if pre != self._pre_settings:
            names = ', '.join(sorted(p.name for p in changes if p.name in _RESTARTING))
            self._pre_settings = pre
            self._restart()
            self.get_logger().info(f'{names} changed: sums, estimate and state file restarted')

    def _new_preprocessor(self) -> None:
        """A new stream: a new preprocessor (its predecessor's counts are kept)."""
        self._retired.update(self.preprocessor.rejected)
        self._retired_events.update(self.preprocessor.events)
        self.preprocessor = Preprocessor(self._pre_settings)
        self._pending = False
        self._anchor_ns = self._window_end_ns = None
        self._pose.reset_clock()
        self._wrench.reset_clock()

    def _restart(self) -> None:
        """New preprocessor, empty sums, no state file (kept: buffered messages, counters)."""
        self._new_preprocessor()
        self.estimator.reset()
        self.uncertainty = None
        self._sample_ns = None
        self._forget_state()

    # ------------------------------------------------------------------ input
    def _on_pose(self, raw: bytes) -> None:
        self._on_input(self._pose, raw)

    def _on_wrench(self, raw: bytes) -> None:
        self._on_input(self._wrench, raw)

    def _on_input(self, inbox: _Inbox, raw: bytes) -> None:
        inbox.add(raw)
        # An executor wake-up costs about 0.3 ms, one per message a third of a core at
        # 1.5 kHz: take what is queued on both inputs, let a few ms more queue, take again.
        inboxes = (self._pose, self._wrench)
        for i in inboxes:
            i.drain(self._drain_limit)
        time.sleep(_COALESCE)
        for i in inboxes:
            i.drain(self._drain_limit)
        self._last_message = time.monotonic()
        # a window is due when the data clock reaches its end
        clocks = [c for c in (i.clock() for i in inboxes) if c is not None]
        if not clocks:
            return
        due = any(len(i.raws) >= _MAX_BUFFERED for i in inboxes)
        window_ns = self._window_ns()
        back_ns = window_ns + int(round(self._pre_settings.jump * _NS))
        end = self._window_end_ns
        if end is None:
            # the first data: the window grid starts with the stream
            starts = [s for s in (i.first() for i in inboxes) if s is not None]
            self._anchor_ns = min(starts or clocks)
            self._window_end_ns = self._anchor_ns + window_ns
        elif all(c < end - back_ns for c in clocks):
            # the streams stepped back in time (a looped bag): a new window grid from here;
            # what came before goes to the core now
            due = True
            self._anchor_ns = min(clocks)
            self._window_end_ns = self._anchor_ns + window_ns
        if due or max(clocks) >= self._window_end_ns:
            self.process(flush=False)

    def _window_ns(self) -> int:
        return max(int(round(self.settings.window * _NS)), 1)

    # ------------------------------------------------------------------ processing
    def _arrays(self) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
        """Buffered messages as arrays (emptied); undecodable ones counted and left out."""
        out = []
        for inbox in (self._pose, self._wrench):
            stamps, values, bad = inbox.decode()
            self._node_rejected[f'{inbox.kind}_undecodable'] += bad
            out.append((stamps, values))
        return out[0], out[1]

    def _ingest(self, flush: bool) -> tuple[Samples, _Window]:
        """Buffered messages -> preprocessor -> sums; the new samples and the window.

        ``flush``: the stream has ended; process to its last sample and start a new stream.
        """
        clocks = [c for c in (i.clock() for i in (self._pose, self._wrench)) if c is not None]
        (pose_stamps, pose_values), (wrench_stamps, wrench_values) = self._arrays()
        pre = self.preprocessor
        pre.push_poses(pose_stamps, pose_values[:, :3], pose_values[:, 3:])
        pre.push_wrenches(wrench_stamps, wrench_values[:, :3], wrench_values[:, 3:])
        if pose_stamps.size or wrench_stamps.size:
            self._pending = True
        samples = pre.finish() if flush else pre.step()
        self.estimator.update(samples.Psi, samples.Gamma, samples.weights)
        if len(samples):
            self._sample_ns = int(samples.stamps[-1])
            self._unsaved += float(samples.weights.sum())
        self._windows += 1
        if flush:
            self._flushes += 1
            self._new_preprocessor()
        elif clocks and self._anchor_ns is not None:
            # next point of the window grid after the data clock
            latest, w = max(clocks), self._window_ns()
            self._window_end_ns = latest + w - (latest - self._anchor_ns) % w
        return samples, _Window(_rate(pose_stamps), _rate(wrench_stamps), len(samples))

    def process(self, *, flush: bool) -> None:
        """One window: buffered messages -> preprocessor -> sums -> CG -> publish, and the
        state file saved when ``state_period`` of data has come since the last save.

        ``flush``: the stream has ended; process to its last sample and start a new stream.
        """
        started = time.perf_counter()
        samples, window = self._ingest(flush)
        sums = self.estimator.sums
        if len(samples) and sums.count and sums.duration >= self.settings.min_duration:
            solve_started = time.perf_counter()
            self._solve()
            window.solve_ms = (time.perf_counter() - solve_started) * 1e3
            self._publish_estimate()
        # saves at the window that brings state_period of data (to the nearest window), and
        # at the end of a stream
        due = self._unsaved >= self.settings.save_every - 0.5 * self.settings.window
        if self._state_path and self._unsaved > 0 and (due or flush):
            self._save_state()
        window.processing_ms = (time.perf_counter() - started) * 1e3
        self._window = window
        self._publish_diagnostics()

    def _solve(self) -> None:
        self.estimator.solve()
        self.uncertainty = self.estimator.uncertainty()

    @property
    def withheld(self) -> tuple[str, ...]:
        """Parts of the estimate that are not identified; ``inertia`` is published only when
        there are none."""
        u = self.uncertainty
        if u is None or self.estimator.parameters is None:
            return _PARTS
        return tuple(part for part in _PARTS if not u.identified[part])

    # ------------------------------------------------------------------ state file
    def _restore_state(self) -> None:
        """Resume the sums from the state file if it is there and trusted (see the module
        docstring); otherwise start empty and say why."""
        path, log = self._state_path, self.get_logger()
        if not os.path.exists(path):
            self._state_note = 'none at start: started empty'
            log.info(
                f'no state file {path} yet: starting empty, saving every '
                f'{self.settings.save_every:g} s of data'
            )
            return
        try:
            self.estimator.load(path, **state_meta(self._pre_settings))
        except Exception as err:  # noqa: B902 - whatever fails, the file is not trusted
            reason = str(err) if isinstance(err, ValueError) else f'{type(err).__name__}: {err}'
            aside = f'{path}.rejected'
            try:
                os.replace(path, aside)
                reason += f' (moved to {aside})'
            except OSError as move_error:
                reason += f' (could not move it aside: {move_error.strerror})'
            self._state_problem = self._state_note = f'ignored at start: {reason}'
            log.warning(f'state file not trusted, starting empty: {reason}')
            return
        sums = self.estimator.sums
        self._resumed = f'{sums.count} samples ({sums.duration:.3f} s of data)'
        self._state_note = f'resumed {self._resumed}'
        self._sample_ns = _saved_stamp(path) or self.get_clock().now().nanoseconds
        log.info(f'resumed {sums.count} samples / {sums.duration:.1f} s of data from {path}')
        if sums.count and sums.duration >= self.settings.min_duration:
            self._solve()
            self._publish_estimate()

    def _save_state(self) -> None:
        sums = self.estimator.sums
        try:
            self.estimator.save(
                self._state_path,
                **state_meta(self._pre_settings),
                last_sample=str(self._sample_ns or 0),
            )
        except (OSError, ValueError) as err:
            problem = f'not saved: {err}'
            if problem != self._state_problem:  # once per new problem, not every window
                self.get_logger().warning(f'state file {self._state_path} {problem}')
            self._state_problem = self._state_note = problem
            return
        self._unsaved = 0.0
        self._saves += 1
        self._state_problem = ''
        self._state_note = f'saved {sums.count} samples ({sums.duration:.3f} s of data)'

    def _forget_state(self) -> None:
        """Delete the state file (a reset, or new settings: its sums no longer apply)."""
        self._unsaved = 0.0
        if not self._state_path:
            return
        try:
            os.unlink(self._state_path)
        except FileNotFoundError:
            pass
        except OSError as err:
            self._state_problem = self._state_note = f'not deleted: {err}'
            self.get_logger().warning(f'state file {self._state_path} {self._state_problem}')
            return
        self._state_problem = ''
        self._state_note = 'deleted (sums restarted)'

    def save_state_on_exit(self) -> tuple[bool, str] | None:
        """A clean shutdown: the buffered input goes into the sums (the stream ends, as at an
        idle flush) and the state file is saved. Publishes and logs nothing (the ROS context
        may be shut down already); returns (saved, a line for the log), or None when there
        was nothing to save."""
        if not self._state_path:
            return None
        if self._pending or any(i.raws for i in (self._pose, self._wrench)):
            self._ingest(flush=True)
        if self._unsaved <= 0:
            return None
        self._save_state()
        if self._state_problem:
            return False, f'state file {self._state_path} {self._state_problem}'
        sums = self.estimator.sums
        return True, (
            f'state saved to {self._state_path}: {sums.count} samples / '
            f'{sums.duration:.1f} s of data'
        )

    # ------------------------------------------------------------------ output
    def _publish_estimate(self) -> None:
        H = self.estimator.H
        assert H is not None  # solve() ran
        params = self.estimator.parameters
        if params is not None and not self.withheld:
            msg = InertiaStamped()
            msg.header.stamp = _time_msg(self._sample_ns or 0)
            msg.header.frame_id = self.settings.body_frame
            I_G = params.inertia
            msg.inertia = Inertia(
                m=params.mass,
                ixx=float(I_G[0, 0]),
                ixy=float(I_G[0, 1]),
                ixz=float(I_G[0, 2]),
                iyy=float(I_G[1, 1]),
                iyz=float(I_G[1, 2]),
                izz=float(I_G[2, 2]),
            )
            msg.inertia.com.x, msg.inertia.com.y, msg.inertia.com.z = (
                float(c) for c in params.com
            )
            self._inertia_pub.publish(msg)
            self._published += 1
        matrix = Float64MultiArray()
        matrix.layout.dim = [
            MultiArrayDimension(label='row', size=4, stride=16),
            MultiArrayDimension(label='column', size=4, stride=4),
        ]
        matrix.layout.data_offset = 0
        matrix.data = [float(x) for x in H.reshape(-1)]
        self._matrix_pub.publish(matrix)
        self._matrices += 1

    @property
    def received(self) -> tuple[int, int]:
        """Pose and wrench messages taken from the subscriptions since the node started."""
        return self._pose.received, self._wrench.received

    @property
    def rejected(self) -> Counter:
        """Rejected input messages by cause since the last reset (core and node causes)."""
        total = Counter()
        total.update(self._retired)
        total.update(self.preprocessor.rejected)
        total.update(self._node_rejected)
        return total

    @property
    def events(self) -> Counter:
        """Repairs of the input since the last reset (interpolated poses, jumps back...)."""
        total = Counter()
        total.update(self._retired_events)
        total.update(self.preprocessor.events)
        return total

    def _not_identified(self) -> str:
        """Why parts of the estimate are withheld, for the status message."""
        u, params = self.uncertainty, self.estimator.parameters
        withheld = ', '.join(self.withheld)
        if u is None or params is None:
            return f'not identified: {withheld}; inertia withheld'
        if not math.isfinite(u.std_mass):
            # the core has no covariance below 12 blocks of data (fayet_ros.uncertainty)
            block = self._est_settings.block
            return (
                f'not identified yet: {withheld} (an uncertainty needs 12 blocks of '
                f'{block:g} s of data, {u.blocks} so far); inertia withheld'
            )
        why = []
        if not u.identified['mass']:
            why.append(f'mass ±{100 * u.std_mass / params.mass:.2g} %')
        if not u.identified['com']:
            why.append(f'com ±{1e3 * float(np.linalg.norm(u.std_com)):.2g} mm')
        if not u.identified['inertia']:
            # absolute: the estimate itself may be anything then
            spread = float(u.std_inertia.max())
            why.append(f'inertia ±{spread:.2g} kg m^2 (too little angular acceleration)')
        if u.unexcited:
            why.append('unexcited: ' + ', '.join(u.unexcited))
        return f'not identified: {"; ".join(why)}; inertia withheld'

    def status(self) -> DiagnosticStatus:
        """The diagnostic status of the identification (also published on /diagnostics).

        WARN while any part of the estimate is not identified (``inertia`` withheld), with
        poor excitation, or when the state file cannot be relied on; never ERROR: data
        problems are counted by cause, and the node goes on."""
        est, sums, w = self.estimator, self.estimator.sums, self._window
        problems = []
        values: list[tuple[str, str]] = [
            ('samples used', str(sums.count)),
            ('data duration (s)', f'{sums.duration:.3f}'),
            ('windows', str(self._windows)),
            ('flushes', str(self._flushes)),
            ('estimates published', str(self._published)),
            ('pseudo_inertia published', str(self._matrices)),
            ('new samples in window', str(w.new_samples)),
            ('pose messages received', str(self._pose.received)),
            ('wrench messages received', str(self._wrench.received)),
            ('pose rate (Hz)', f'{w.pose_rate:.1f}'),
            ('wrench rate (Hz)', f'{w.wrench_rate:.1f}'),
        ]
        rejected = self.rejected
        values.append(('rejected', str(sum(rejected.values()))))
        values += [(f'rejected: {cause}', str(n)) for cause, n in sorted(rejected.items())]
        events = dict.fromkeys(_EVENTS, 0) | dict(self.events)  # the known ones always
        values += [(f'event: {name}', str(n)) for name, n in sorted(events.items())]
        values.append(('window processing time (ms)', f'{w.processing_ms:.3f}'))
        values += [
            ('state file', self._state_path or 'off'),
            ('state file status', self._state_note),
            ('state resumed at start', self._resumed),
            ('state saves', str(self._saves)),
            ('state unsaved data (s)', f'{self._unsaved:.3f}'),
        ]
        withheld = self.withheld
        values.append(('withheld', ', '.join(withheld) if withheld else 'none'))
        params, result, u = est.parameters, est.result, self.uncertainty
        if result is None or params is None:
            remaining = max(self.settings.min_duration - sums.duration, 0.0)
            summary = (
                f'collecting data: {sums.duration:.1f} s, first estimate in {remaining:.1f} s'
            )
        else:
            N, _ = sums.normal_equations()
            condition = float(np.linalg.cond(N))
            consistency = check_consistency(est.H)
            constrained = est.constrained
            values += [
                ('CG iterations', str(result.iterations)),
                ('CG converged', str(result.converged)),
                ('CG gradient norm', f'{result.gradient_norm:.3e}'),
                ('solve time (ms)', f'{w.solve_ms:.3f}'),
                ('residual RMS', f'{est.residual_rms:.6g}'),
                ('force weight (1/m)', f'{est.force_weight:.6g}'),
                ('condition number', f'{condition:.4g}'),
                ('physically consistent', str(consistency.consistent)),
                ('H min eigenvalue (relative)', f'{consistency.min_eigenvalue:.3e}'),
                ('constraint H > 0 active', str(bool(constrained and constrained.active))),
                (
                    'unconstrained distance (relative)',
                    f'{constrained.distance if constrained else 0.0:.3e}',
                ),
                ('mass (kg)', f'{params.mass:.6g}'),
                ('com (m)', _vector(params.com)),
            ]
            if u is not None:
                values += [
                    ('mass std (kg)', f'{u.std_mass:.3g}'),
                    ('com std (m)', '[' + ', '.join(f'{x:.3g}' for x in u.std_com) + ']'),
                    ('inertia std max (kg m^2)', f'{float(u.std_inertia.max()):.3g}'),
                    ('condition number (unit diagonal)', f'{u.condition:.4g}'),
                    ('unexcited directions', '; '.join(u.unexcited) or 'none'),
                    ('uncertainty blocks', str(u.blocks)),
                ]
                values += [(f'identified: {p}', str(bool(u.identified[p]))) for p in _PARTS]
            if withheld:
                problems.append(self._not_identified())
            if not consistency.consistent:
                problems.append('estimate not physically consistent')
            if not condition <= self.settings.max_condition:
                problems.append(f'poor excitation (condition number {condition:.3g})')
            c = params.com
            summary = (
                f'm {params.mass:.5g} kg, com [{c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}] m '
                f'from {sums.duration:.1f} s of data'
            )
        if self._state_problem:
            problems.append(f'state file {self._state_problem}')
        message = '; '.join(problems) + ' - ' + summary if problems else summary
        level = DiagnosticStatus.WARN if problems or withheld else DiagnosticStatus.OK
        idle = time.monotonic() - self._last_message
        if idle > max(2 * self.settings.window, 1.0):
            message += f' (no input for {idle:.1f} s)'
        return DiagnosticStatus(
            level=level,
            name=STATUS_NAME,
            message=message,
            hardware_id=self.settings.body_frame,
            values=[KeyValue(key=k, value=v) for k, v in values],
        )

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._diagnostics_pub.publish(msg)
        self._last_diagnostics = time.monotonic()

    # ------------------------------------------------------------------ timers, services
    def _on_idle(self) -> None:
        now = time.monotonic()
        flush_after = self.settings.flush_after
        buffered = any(i.raws for i in (self._pose, self._wrench))
        if (
            flush_after > 0
            and now - self._last_message >= flush_after
            and (buffered or self._pending)
        ):
            self.process(flush=True)
        elif now - self._last_diagnostics >= _DIAGNOSTICS_PERIOD:
            self._publish_diagnostics()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        sums = self.estimator.sums
        count, duration = sums.count, sums.duration
        self._pose.clear()
        self._wrench.clear()
        self._restart()
        self._retired.clear()
        self._retired_events.clear()
        self._node_rejected.clear()
        self._windows = self._flushes = self._published = self._matrices = 0
        self._window = _Window()
        response.success = True
        response.message = f'cleared {count} samples ({duration:.1f} s of data) and the estimate'
        if self._state_path:
            response.message += f'; state file {self._state_note}'
        self.get_logger().info(f'reset: {response.message}')
        self._publish_diagnostics()
        return response


_USAGE = """usage: fayet_node [--ros-args -r pose:=TOPIC -r wrench:=TOPIC -p NAME:=VALUE ...]

Live identification of a payload's mass, centre of mass and inertia from PoseStamped
(pose) and WrenchStamped (wrench) topics; publishes inertia, ~/pseudo_inertia and
/diagnostics, and offers ~/reset. Parameters:
"""


def _usage() -> str:
    lines = [_USAGE]
    for name, (default, descriptor) in _PARAMETERS.items():
        lines.append(f'  {name} (default {default!r}): {descriptor.description}')
    return '\n'.join(lines)


def main(args: list[str] | None = None) -> int:
    """Console entry ``fayet_node``: spin the node until Ctrl-C or SIGTERM (exit status 0).

    ``args``: the command-line arguments after the program name (default ``sys.argv[1:]``).
    """
    argv = [NODE_NAME, *(sys.argv[1:] if args is None else args)]
    extra = rclpy.utilities.remove_ros_args(argv)[1:]
    if any(a in ('-h', '--help') for a in extra):
        print(_usage())
        return 0
    if extra:
        print(
            f'error: unexpected arguments {extra} (ROS arguments go after --ros-args)',
            file=sys.stderr,
        )
        return 2
    node: FayetNode | None = None
    executor: SingleThreadedExecutor | None = None
    try:
        rclpy.init(args=argv)
        executor = SingleThreadedExecutor()
        try:
            node = FayetNode()
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as err:  # noqa: B902 - a bad parameter given on the command line
            print(f'error: {err}', file=sys.stderr)
            return 1
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # Ctrl-C or SIGTERM: a normal end
    except Exception:  # noqa: B902
        if rclpy.ok():
            raise
        # SIGTERM shut the context down while the executor was building its wait set
        # (rclpy raises RCLError 'context is not valid' then): a normal end too
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=0.0)
        if node is not None:
            saved = node.save_state_on_exit()
            node.destroy_node()
            if saved is not None:  # logged after destroy_node: /rosout is shut down by now
                log = node.get_logger()
                (log.info if saved[0] else log.warning)(saved[1])
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
