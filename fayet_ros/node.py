"""``fayet_node``: live identification of a payload's inertia from pose and wrench topics.

The node is a thin rclpy adapter around the ROS-free core: its subscription callbacks only
store the serialized messages; every ``window`` seconds of data (header-stamp time) it turns
them into arrays, pushes them into one :class:`fayet_ros.kinematics.Preprocessor`, adds the
filtered samples to one :class:`fayet_ros.estimator.Estimator`, re-solves H by warm-started
conjugate gradients and publishes the estimate.

Words used at this edge (the core's symbols are defined in its modules):

- ``pose`` (topic, geometry_msgs/PoseStamped): pose of the body frame B in the world W
- ``wrench`` (topic, geometry_msgs/WrenchStamped): wrench applied to the body, about the
  origin of B, in B or W axes (parameter ``wrench_frame``); see DESIGN.md section 1
- ``inertia`` (topic, geometry_msgs/InertiaStamped): the estimate, mass [kg], centre of mass
  [m] in B and inertia tensor about the centre of mass in B axes [kg m^2]
- ``~/pseudo_inertia`` (std_msgs/Float64MultiArray): the Fayet matrix H, 4x4 row-major
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status ``fayet_node: identification``
- ``~/reset`` (std_srvs/Trigger): forget all data and the estimate (a new payload)
- window: seconds of data between two estimates, measured on the header stamps, so that a
  bag replayed at any rate gives the same windows
- data duration: seconds of data in the running sums (the estimator's time weights)
- latency: how long in data time a message is held so that late ones fall into order
- idle flush: when no message has arrived for ``flush_after`` seconds (wall time), the end
  of the stream is processed to its last sample (the core's ``finish``, as offline) and the
  next data start a new stream
- stamp outlier: a message stamped more than ``max(10 s, 3 windows) + latency`` away from the
  median stamp of its window (a clock glitch, garbage); dropped and counted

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

from fayet_ros.estimator import Estimator, EstimatorSettings
from fayet_ros.inertia import check_consistency
from fayet_ros.kinematics import Preprocessor, PreprocessSettings

__all__ = ['FayetNode', 'NodeSettings', 'decode_stamped', 'main']

NODE_NAME = 'fayet_node'
STATUS_NAME = 'fayet_node: identification'

_NS = 1_000_000_000
# Every raw message beyond this many in one input buffer forces a window (memory bound even
# when the stamps never reach the window's end, e.g. a bag looped with its old stamps).
_MAX_BUFFERED = 200_000
# A stamp farther than this from the median stamp of its window is an outlier [s]
_OUTLIER_MIN_SPAN = 10.0
# Samples the core needs after a step back in time to call it a jump (not a lone old stamp)
_JUMP_CONFIRMATION = 10
_COALESCE = 0.01  # s to let input queue up after a wake-up, before taking it
_DIAGNOSTICS_PERIOD = 1.0  # s of wall time between diagnostics when no window completes
_IDLE_TICK = 0.1  # s of wall time between idle checks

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
    """

    window: float = 1.0
    min_duration: float = 3.0
    body_frame: str = 'body'
    flush_after: float = 1.0
    max_condition: float = 1e3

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
    )
    # with forgetting the sums hold at most half_life / ln 2 seconds of data
    if est.half_life > 0 and node.min_duration >= est.half_life / math.log(2):
        raise ValueError(
            f'Expected min_duration < half_life / ln 2 = {est.half_life / math.log(2):g} s '
            f'(the most data the forgetting keeps), got min_duration {node.min_duration:g} s '
            f'and half_life {est.half_life:g} s.'
        )
    return pre, est, node


# ---------------------------------------------------------------------------- messages


def _pose_values(msg: PoseStamped) -> list[float]:
    p, q = msg.pose.position, msg.pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def _wrench_values(msg: WrenchStamped) -> list[float]:
    f, t = msg.wrench.force, msg.wrench.torque
    return [f.x, f.y, f.z, t.x, t.y, t.z]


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
    stamps = np.zeros(n, np.int64)
    values = np.zeros((n, nfloat))
    done = np.zeros(n, bool)
    if n == 0:
        return stamps, values, 0
    lengths = np.fromiter(map(len, raws), np.int64, n)
    for length in np.unique(lengths).tolist():
        pad_end = length - 4 - 8 * nfloat
        if pad_end < 16 or pad_end % 8:
            continue
        rows = np.flatnonzero(lengths == length)
        buf = np.frombuffer(b''.join([raws[i] for i in rows.tolist()]), np.uint8)
        buf = buf.reshape(rows.size, length)
        strlen = np.ascontiguousarray(buf[:, 12:16]).view('<u4')[:, 0].astype(np.int64)
        good = (buf[:, 0] == 0) & (buf[:, 1] == 1) & (strlen >= 1)
        good &= (12 + strlen + 7) // 8 * 8 == pad_end
        good &= buf[np.arange(rows.size), 15 + np.clip(strlen, 1, pad_end - 12)] == 0
        sel = buf[good]
        sec = np.ascontiguousarray(sel[:, 4:8]).view('<i4')[:, 0].astype(np.int64)
        nsec = np.ascontiguousarray(sel[:, 8:12]).view('<u4')[:, 0].astype(np.int64)
        idx = rows[good]
        stamps[idx] = sec * _NS + nsec
        values[idx] = np.ascontiguousarray(sel[:, 4 + pad_end :]).view('<f8')
        done[idx] = True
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


def unconfirmed_tail(stamps: NDArray[np.int64], newest: int | None, jump_ns: int) -> int:
    """Length of a run of fewer than 10 stamps at the end of a batch that step back in time
    by more than ``jump_ns`` from the newest stamp before them (0 if there is none).

    The core's Preprocessor tells a jump back in time (a looped bag: start over) from a lone
    old stamp (reject it) by the 10 samples that follow, but it also takes the end of a push
    as confirmation: an old stamp that happens to come last in a push starts the stream
    over, and the other stream is then rejected until it too steps back. So the node holds
    such a tail back until the next window shows what it is.
    """
    n = stamps.size
    if n == 0:
        return 0
    ahead = np.maximum.accumulate(stamps if newest is None else np.maximum(stamps, newest))
    prev = np.concatenate([[ahead[0] if newest is None else newest], ahead[:-1]])
    forward = np.flatnonzero(stamps >= prev - jump_ns)
    run = n - (int(forward[-1]) + 1 if forward.size else 0)
    return run if run < _JUMP_CONFIRMATION else 0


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
        # decoded samples held back for the next push (see unconfirmed_tail)
        self.held: tuple[NDArray[np.int64], NDArray[np.float64]] = (
            np.zeros(0, np.int64),
            np.zeros((0, nfloat)),
        )
        self.newest: int | None = None  # newest stamp of the last push to the core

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

    def decode(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
        """Arrays of the stored messages (emptied)."""
        raws, self.raws = self.raws, []
        return decode_stamped(raws, self.nfloat, self.msg_type, self.values_of)

    def release(
        self, stamps: NDArray[np.int64], values: NDArray[np.float64], jump_ns: int, flush: bool
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """The held samples and these, less an unconfirmed tail (held) unless flushing."""
        stamps = np.concatenate([self.held[0], stamps])
        values = np.concatenate([self.held[1], values])
        hold = 0 if flush else unconfirmed_tail(stamps, self.newest, jump_ns)
        n = stamps.size - hold
        self.held = (stamps[n:], values[n:])
        if n:
            self.newest = int(stamps[:n].max())
        return stamps[:n], values[:n]

    def clear(self) -> None:
        """Forget stored and held messages."""
        self.raws.clear()
        self.held = (self.held[0][:0], self.held[1][:0])
        self.newest = None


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


class FayetNode(Node):
    """The live identification node (see the module docstring for topics and words)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in _PARAMETERS.items():
            self.declare_parameter(name, default, descriptor)
        self._pre_settings, self._est_settings, self.settings = settings_from(self._values())
        self.preprocessor = Preprocessor(self._pre_settings)
        self.estimator = Estimator(self._est_settings)
        self._retired: Counter = Counter()  # rejections of preprocessors replaced since reset
        self._retired_events: Counter = Counter()
        self._node_rejected: Counter = Counter()  # rejections by the node itself
        self._window = _Window()
        self._windows = 0  # windows processed since reset
        self._flushes = 0
        self._published = 0  # estimates published since reset
        self._anchor_ns: int | None = None  # first stamp of the stream: window grid origin
        self._window_end_ns: int | None = None
        self._latest_ns: int | None = None  # latest stamp of the last window pushed
        self._sample_ns: int | None = None  # stamp of the latest estimator sample
        self._pending = False  # data pushed since the last flush
        self._last_message = time.monotonic()
        self._last_diagnostics = -math.inf

        depth = self.get_parameter('queue_depth').value
        qos_in = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self._pose = _Inbox('pose', 7, PoseStamped, _pose_values)
        self._wrench = _Inbox('wrench', 6, WrenchStamped, _wrench_values)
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
            self.get_logger().info(f'{names} changed: sums and estimate restarted')

    def _new_preprocessor(self) -> None:
        """A new stream: a new preprocessor (its predecessor's counts are kept)."""
        self._retired.update(self.preprocessor.rejected)
        self._retired_events.update(self.preprocessor.events)
        self.preprocessor = Preprocessor(self._pre_settings)
        self._pending = False
        self._latest_ns = None
        self._anchor_ns = self._window_end_ns = None
        self._pose.newest = self._wrench.newest = None

    def _restart(self) -> None:
        """New preprocessor and empty sums (kept: buffered messages and counters)."""
        self._new_preprocessor()
        self.estimator.reset()
        self._sample_ns = None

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
        # a window is due when a stamp reaches its end (data time)
        due = False
        window_ns = self._window_ns()
        back_ns = window_ns + int(round(self._pre_settings.jump * _NS))
        for i in inboxes:
            stamp = _stamp_of(i.raws[-1]) if i.raws else None
            if stamp is None:
                continue
            if self._window_end_ns is None or stamp < self._window_end_ns - back_ns:
                # the first stamp, or the stream stepped back in time (a looped bag): a new
                # window grid from here; what came before goes to the core now
                due = self._window_end_ns is not None
                self._anchor_ns = stamp
                self._window_end_ns = stamp + window_ns
            due = due or stamp >= self._window_end_ns or len(i.raws) >= _MAX_BUFFERED
        if due:
            self.process(flush=False)

    def _window_ns(self) -> int:
        return max(int(round(self.settings.window * _NS)), 1)

    # ------------------------------------------------------------------ processing
    def _arrays(self, flush: bool) -> tuple[tuple[NDArray, NDArray], tuple[NDArray, NDArray]]:
        """Buffered messages as arrays to push now (emptied); stamp outliers counted and
        left out; an unconfirmed tail held back (unless flushing)."""
        inboxes = (self._pose, self._wrench)
        decoded = []
        for inbox in inboxes:
            stamps, values, bad = inbox.decode()
            self._node_rejected[f'{inbox.kind}_undecodable'] += bad
            decoded.append((stamps, values))
        both = np.concatenate([decoded[0][0], decoded[1][0]])
        limit = int(
            (max(_OUTLIER_MIN_SPAN, 3 * self.settings.window) + self._pre_settings.latency) * _NS
        )
        reference = int(np.median(both)) if both.size else 0
        jump_ns = int(round(self._pre_settings.jump * _NS))
        out = []
        for inbox, (stamps, values) in zip(inboxes, decoded, strict=True):
            keep = np.abs(stamps - reference) <= limit
            self._node_rejected[f'{inbox.kind}_stamp_outlier'] += int((~keep).sum())
            out.append(inbox.release(stamps[keep], values[keep], jump_ns, flush))
        return out[0], out[1]

    def process(self, *, flush: bool) -> None:
        """One window: buffered messages -> preprocessor -> sums -> CG -> publish.

        ``flush``: the stream has ended; process to its last sample and start a new stream.
        """
        started = time.perf_counter()
        (pose_stamps, pose_values), (wrench_stamps, wrench_values) = self._arrays(flush)
        pre = self.preprocessor
        pre.push_poses(pose_stamps, pose_values[:, :3], pose_values[:, 3:])
        pre.push_wrenches(wrench_stamps, wrench_values[:, :3], wrench_values[:, 3:])
        stamps = [int(s.max()) for s in (pose_stamps, wrench_stamps) if s.size]
        if stamps:
            # of this window, not of all time: after a jump back the grid follows the data
            self._latest_ns = max(stamps)
            self._pending = True
        latest = self._latest_ns
        samples = pre.finish() if flush else pre.step()
        self.estimator.update(samples.Psi, samples.Gamma, samples.weights)
        if len(samples):
            self._sample_ns = int(samples.stamps[-1])
        window = _Window(_rate(pose_stamps), _rate(wrench_stamps), len(samples))
        self._windows += 1
        sums = self.estimator.sums
        if len(samples) and sums.count and sums.duration >= self.settings.min_duration:
            solve_started = time.perf_counter()
            self.estimator.solve()
            window.solve_ms = (time.perf_counter() - solve_started) * 1e3
            self._publish_estimate()
        if flush:
            self._flushes += 1
            self._new_preprocessor()
        elif latest is not None and self._anchor_ns is not None:
            # next point of the window grid after the latest stamp
            w = self._window_ns()
            self._window_end_ns = latest + w - (latest - self._anchor_ns) % w
        window.processing_ms = (time.perf_counter() - started) * 1e3
        self._window = window
        self._publish_diagnostics()

    # ------------------------------------------------------------------ output
    def _publish_estimate(self) -> None:
        H = self.estimator.H
        assert H is not None  # solve() ran
        stamp = _time_msg(self._sample_ns or 0)
        params = self.estimator.parameters
        if params is not None:
            msg = InertiaStamped()
            msg.header.stamp = stamp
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

    def status(self) -> DiagnosticStatus:
        """The diagnostic status of the identification (also published on /diagnostics)."""
        est, sums, w = self.estimator, self.estimator.sums, self._window
        level = DiagnosticStatus.OK
        problems = []
        values: list[tuple[str, str]] = [
            ('samples used', str(sums.count)),
            ('data duration (s)', f'{sums.duration:.3f}'),
            ('windows', str(self._windows)),
            ('flushes', str(self._flushes)),
            ('estimates published', str(self._published)),
            ('new samples in window', str(w.new_samples)),
            ('pose messages received', str(self._pose.received)),
            ('wrench messages received', str(self._wrench.received)),
            ('pose rate (Hz)', f'{w.pose_rate:.1f}'),
            ('wrench rate (Hz)', f'{w.wrench_rate:.1f}'),
        ]
        rejected = self.rejected
        values.append(('rejected', str(sum(rejected.values()))))
        values += [(f'rejected: {cause}', str(n)) for cause, n in sorted(rejected.items())]
        values += [(f'event: {name}', str(n)) for name, n in sorted(self.events.items())]
        values.append(('window processing time (ms)', f'{w.processing_ms:.3f}'))
        if est.H is None:
            remaining = max(self.settings.min_duration - sums.duration, 0.0)
            message = (
                f'collecting data: {sums.duration:.1f} s, first estimate in {remaining:.1f} s'
            )
        else:
            result = est.result
            assert result is not None
            N, _ = sums.normal_equations()
            condition = float(np.linalg.cond(N))
            consistency = check_consistency(est.H)
            values += [
                ('CG iterations', str(result.iterations)),
                ('CG converged', str(result.converged)),
                ('CG gradient norm', f'{result.gradient_norm:.3e}'),
                ('solve time (ms)', f'{w.solve_ms:.3f}'),
                ('residual RMS', f'{est.residual_rms:.6g}'),
                ('condition number', f'{condition:.4g}'),
                ('physically consistent', str(consistency.consistent)),
                ('H min eigenvalue (relative)', f'{consistency.min_eigenvalue:.3e}'),
            ]
            if not consistency.consistent:
                problems.append('estimate not physically consistent')
            if not condition <= self.settings.max_condition:
                problems.append(f'poor excitation (condition number {condition:.3g})')
            params = est.parameters
            if params is not None:
                c = params.com
                message = (
                    f'm {params.mass:.5g} kg, com [{c[0]:.4f}, {c[1]:.4f}, {c[2]:.4f}] m '
                    f'from {sums.duration:.1f} s of data'
                )
                values.append(('mass (kg)', f'{params.mass:.6g}'))
            else:
                message = 'estimated mass not positive'
            if problems:
                level = DiagnosticStatus.WARN
                message = '; '.join(problems) + ' - ' + message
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
        buffered = any(len(i.raws) or i.held[0].size for i in (self._pose, self._wrench))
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
        self._windows = self._flushes = self._published = 0
        self._window = _Window()
        response.success = True
        response.message = f'cleared {count} samples ({duration:.1f} s of data) and the estimate'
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
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
