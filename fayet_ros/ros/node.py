"""``fayet_node``: live identification of a payload's inertia from pose and wrench topics.

The node is wiring around :class:`fayet_ros.pipeline.identifier.Identifier` (the same pipeline as
``fayet_identify``): its parameters, subscriptions, publishers, timers and services. The
subscription callbacks take the serialized messages, decode them with numpy
(:mod:`fayet_ros.bag.cdr`) and push the arrays into the pipeline, which cuts them into windows
of data time and returns an estimate per window; the node publishes it.

Words used at this edge (the pipeline's words are defined in :mod:`fayet_ros.pipeline.identifier`):

- ``pose`` (topic, geometry_msgs/PoseStamped): pose of the body frame B in the world W
- ``wrench`` (topic, geometry_msgs/WrenchStamped): wrench applied to the body, about the
  origin of B, in B or W axes (parameter ``wrench_frame``); see docs/method.md, section 2
- ``inertia`` (topic, geometry_msgs/InertiaStamped): the estimate, mass [kg], centre of mass
  [m] in B and inertia tensor about the centre of mass in B axes [kg m^2]; published only
  while mass, com and inertia are all identified (a consumer keeps the last one it got: the
  topic is latched); a field is never filled with NaN, zeros or noise
- ``~/pseudo_inertia`` (std_msgs/Float64MultiArray): the Fayet matrix H, 4x4 row-major, of
  every estimate (the physically consistent least-squares solution, identified or not)
- ``~/markers`` (visualization_msgs/MarkerArray, latched, frame of ``inertia``): every
  estimate as RViz shapes (:mod:`fayet_ros.report.markers`: the COM, the equivalent uniform
  box, the COM's ±2σ ellipsoid, coloured by what is identified); DELETE when withdrawn
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status ``fayet_node:
  identification`` (:func:`fayet_ros.report.report.node_status`): WARN while parts are withheld (it
  says which and why), with poor excitation, while more than 1 % of an input's messages are
  missing (gaps in its stamps), or when the state file cannot be relied on
- ``~/reset`` (std_srvs/Trigger): forget all data, the estimate and the state file (a new
  payload); ``~/save`` (std_srvs/Trigger): write the estimate's files, only in
  ``output_dir`` (fixed at start-up, :mod:`fayet_ros.pipeline.saving`)
- idle flush: when no message has arrived for ``flush_after`` seconds (wall time), the
  stream is processed to its last sample (as offline) and the next data start a new stream
- poses from a robot (``pose_source: joint_states``): instead of ``pose``, the node
  subscribes ``joint_states`` (sensor_msgs/JointState) and, unless ``urdf_file`` is set,
  ``robot_description`` (std_msgs/String, reliable, transient local: robot_state_publisher's
  latched URDF); forward kinematics gives the pose of ``body_frame`` (default: the wrench's
  frame) in ``base_frame`` (default: the URDF's root) at each joint state
  (:class:`fayet_ros.robot.live.LiveJointStates`), and the wrench is moved from the sensor's
  frame into B when they differ. A URDF that does not parse, a frame not in it or joint
  states lacking a joint of the chain: a diagnostics ERROR saying so, the messages counted as
  rejected by cause, and the node goes on (a new robot_description is parsed on a thread of
  its own and taken when parsed; one above ``max_description_size`` is refused unread)

Input: both subscriptions are best-effort (which matches best-effort and reliable
publishers; ``qos_overrides./wrench.subscription.reliability:=reliable`` and likewise for
the pose or joint states make them reliable at start-up) and keep the last ``queue_depth``
messages, serialized (``raw``; one above ``max_message_size`` is dropped undecoded and
counted, ``*_too_large``). rclpy's executor rebuilds its wait set for every message
it dispatches (about 0.3 ms: with a callback per message, at most 3-4 thousand messages per
second and half a core at 1.5 kHz); so a callback takes every message already queued on both
subscriptions (``take_message``), waits 10 ms for more and takes again. Measured with 1 kHz
wrench + 500 Hz pose: see README.
"""

from __future__ import annotations

from collections.abc import Callable
import math
import signal
import sys
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import InertiaStamped, PoseStamped, WrenchStamped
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
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from fayet_ros.bag import cdr
from fayet_ros.core.stamps import NS
from fayet_ros.pipeline import saving
from fayet_ros.pipeline.config import SettingsError
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.parameters import PARAMETERS, Param, settings_from
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO
from fayet_ros.report import report
from fayet_ros.report.markers import Shape, estimate_shapes, shapes
from fayet_ros.robot.live import LiveJointStates

__all__ = ['FayetNode', 'decode_stamped', 'main']

NODE_NAME = 'fayet_node'
STATUS_NAME = 'fayet_node: identification'

_COALESCE = 0.01  # s to let input queue up after a wake-up, before taking it
_DIAGNOSTICS_PERIOD = 1.0  # s of wall time between diagnostics when no window completes
_IDLE_TICK = 0.1  # s of wall time between idle checks
_STOP_POLL = 0.1  # s of wall time: longest wait of the spin loop (a signal ends it then)
_CONTACT_WAIT = 5_000_000_000  # ns a wrench stamp waits for its contact wrench, at most
_CONTACT_BURST = 50  # contact wrenches published per callback at least


def _recent_stamps(stamps: np.ndarray) -> np.ndarray:
    """The stamps within _CONTACT_WAIT of the newest (older ones will never be reached)."""
    return stamps[stamps >= stamps.max() - _CONTACT_WAIT] if stamps.size else stamps


_LEVELS = {
    'OK': DiagnosticStatus.OK,
    'WARN': DiagnosticStatus.WARN,
    'ERROR': DiagnosticStatus.ERROR,
}
_BODY = 'body'  # header.frame_id of the estimate while no body frame is known


def _descriptor(param: Param) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(
        description=param.description,
        additional_constraints=param.constraints,
        read_only=param.read_only,
        dynamic_typing=param.dynamic,
    )
    if param.float_range is not None:
        lo, hi = param.float_range
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=lo, to_value=hi, step=0.0)
        ]
    if param.int_range is not None:
        lo, hi, step = param.int_range
        descriptor.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=step)]
    return descriptor


# ---------------------------------------------------------------------------- messages


def decode_stamped(
    raws: list[bytes],
    nfloat: int,
    msg_type: type,
    values_of: Callable[[Any], list[float]],
) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
    """Header stamps and float64 body of serialized stamped messages, many at once.

    Little-endian XCDR1 (what rmw_fastrtps sends) is decoded with numpy
    (:func:`fayet_ros.bag.cdr.decode_stamped`); any other message is deserialized by rclpy.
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
            stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
            values[i] = values_of(msg)
            done[i] = True
        except Exception:  # noqa: BLE001 - any failure means: not a message of this type
            pass
    undecodable = int(n - done.sum())
    if undecodable:
        stamps, values = stamps[done], values[done]
    return stamps, values, undecodable


def _markers(drawn: list[Shape], header: Header) -> MarkerArray:
    """``~/markers``: one Marker per shape (:mod:`fayet_ros.report.markers`)."""
    out = MarkerArray()
    for s in drawn:
        m = Marker(header=header, ns=s.ns, id=s.id, frame_locked=True)
        m.type = Marker.CUBE if s.kind == 'cube' else Marker.SPHERE
        m.action = Marker.ADD if s.visible else Marker.DELETE
        p, o, c = m.pose.position, m.pose.orientation, m.color
        p.x, p.y, p.z = (float(v) for v in s.position)
        o.x, o.y, o.z, o.w = (float(v) for v in s.orientation)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s.scale)
        c.r, c.g, c.b, c.a = (float(v) for v in s.color)
        out.markers.append(m)
    return out


def _time_msg(stamp_ns: int) -> Time:
    sec, nsec = divmod(int(stamp_ns), NS)
    return Time(sec=int(sec), nanosec=int(nsec))


class _Inbox:
    """Serialized messages of one input topic, taken from the subscription in bulk."""

    def __init__(
        self, kind: str, nfloat: int, msg_type: type, values_of: Callable, limit: int
    ) -> None:
        self.kind = kind  # 'pose', 'wrench' or 'joint_state': prefix of the rejection causes
        self.nfloat = nfloat
        self.msg_type = msg_type
        self.values_of = values_of
        self.limit = limit  # bytes: a larger message is dropped undecoded
        self.raws: list[bytes] = []
        self.too_large = 0  # dropped, not yet counted by the pipeline
        self.received = 0  # messages taken since the node started
        self.subscription: Any = None
        self.last = time.monotonic()  # when a message last came (wall clock)

    def _keep(self, raw: bytes) -> None:
        if len(raw) > self.limit:
            self.too_large += 1
        else:
            self.raws.append(raw)

    def add(self, raw: bytes) -> None:
        """Store one message (the one the executor took)."""
        self._keep(raw)
        self.received += 1
        self.last = time.monotonic()

    @property
    def silence(self) -> tuple[str, str, float]:
        """(topic, message type, seconds since its last message)."""
        kind = f'{self.msg_type.__module__.split(".")[0]}/{self.msg_type.__name__}'
        return self.subscription.topic_name, kind, time.monotonic() - self.last

    def drain(self, limit: int) -> None:
        """Store every message already queued on the subscription (at most limit)."""
        count = 0
        handle = self.subscription.handle
        with handle:
            while count < limit:
                taken = handle.take_message(self.msg_type, True)
                if taken is None:
                    break
                self._keep(taken[0])
                count += 1
        self.received += count
        if count:
            self.last = time.monotonic()

    def decode(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int]:
        """Arrays of the stored messages (emptied), and how many did not decode."""
        raws, self.raws = self.raws, []
        return decode_stamped(raws, self.nfloat, self.msg_type, self.values_of)

    def decode_wrenches(self) -> tuple[NDArray[np.int64], NDArray[np.float64], int, str | None]:
        """As :meth:`decode`, and the first message's header.frame_id (None if none)."""
        frame_id = None
        if self.raws:
            _, _, done, frame_id = cdr.decode_stamped(self.raws[:1], self.nfloat)
            if not done[0]:
                try:
                    frame_id = deserialize_message(self.raws[0], self.msg_type).header.frame_id
                except Exception:  # noqa: BLE001 - undecodable: counted by decode()
                    frame_id = None
        return (*self.decode(), frame_id)


def decode_joint_states(
    raws: list[bytes],
) -> tuple[NDArray[np.int64], list[cdr.JointStateGroup], int]:
    """Header stamps and positions of serialized JointStates (numpy, by layout:
    :func:`fayet_ros.bag.cdr.decode_joint_states`; rclpy's deserializer for the rest), and the
    number that could not be used (not a JointState, or fewer positions than names)."""
    stamps, groups, failed, _ = cdr.decode_joint_states(raws)
    if not failed.size:
        return stamps, groups, 0
    bad: list[int] = []
    extra: dict[tuple[str, ...], list[tuple[int, list[float]]]] = {}
    for i in failed.tolist():
        try:
            msg = deserialize_message(raws[i], JointState)
        except Exception:  # noqa: BLE001 - not a JointState
            bad.append(i)
            continue
        if len(msg.position) != len(msg.name):
            bad.append(i)
            continue
        stamps[i] = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        extra.setdefault(tuple(msg.name), []).append((i, list(msg.position)))
    for names, rows in extra.items():
        positions = np.array([p for _, p in rows], np.float64).reshape(len(rows), len(names))
        groups.append(cdr.JointStateGroup(np.array([r for r, _ in rows], np.intp), names,
                                          positions))  # fmt: skip
    if bad:
        keep = np.ones(len(raws), bool)
        keep[bad] = False
        index = np.cumsum(keep) - 1
        stamps = stamps[keep]
        groups = [cdr.JointStateGroup(index[g.rows], g.names, g.positions) for g in groups]
    return stamps, groups, len(bad)


class FayetNode(Node):
    """The live identification node (see the module docstring for topics and words).

    ``identifier``: the pipeline (its ``estimator``, ``preprocessor``, ``estimate``)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(descriptor))
        pipeline, self.settings = settings_from(self._values())
        limit = self.settings.max_message_size
        self.identifier = Identifier(pipeline, log=self._log)
        self._published = 0  # estimates published on `inertia` since reset
        self._matrices = 0  # estimates published on ~/pseudo_inertia since reset
        self._last_message = time.monotonic()
        self._last_diagnostics = -math.inf
        self._wrench_frame: str | None = None  # header.frame_id of the first wrench
        self._error = ''  # a settings error the data showed (the diagnostics say it)

        depth = self.get_parameter('queue_depth').value
        qos_in = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        # the inputs' reliability can be set at start-up as in rclcpp nodes:
        # -p qos_overrides./wrench.subscription.reliability:=reliable (a reliable
        # subscription does not match best-effort publishers, and has lost messages resent)
        overridable = QoSOverridingOptions([QoSPolicyKind.RELIABILITY])
        self._pose = _Inbox('pose', 7, PoseStamped, cdr.pose_floats, limit)
        self._wrench = _Inbox('wrench', 6, WrenchStamped, cdr.wrench_floats, limit)
        self._drain_limit = depth
        self.robot: LiveJointStates | None = None
        if self.settings.pose_source == 'joint_states':
            # the pose inbox takes JointState messages; they are decoded by layout
            self._pose = _Inbox('joint_state', 0, JointState, list, limit)
            # descriptions are parsed on a thread of their own; it wakes the executor here
            parsed = self.create_guard_condition(self._on_parsed)
            self.robot = LiveJointStates(
                urdf_file=self.settings.urdf_file,
                base_frame=self.settings.base_frame,
                body_frame=self.settings.body_frame,
                hold=depth,
                description_limit=self.settings.max_description_size,
                decode=lambda raw: deserialize_message(raw, String).data,
                notify=parsed.trigger,
            )
            self._pose.subscription = self.create_subscription(
                JointState,
                'joint_states',
                self._on_pose,
                qos_in,
                raw=True,
                qos_overriding_options=overridable,
            )
            if self.settings.urdf_file:
                self._log_robot(f'robot description from {self.settings.urdf_file}')
            else:
                latched_in = QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL,
                )
                self.create_subscription(
                    String, 'robot_description', self._on_description, latched_in, raw=True
                )
        else:
            self._pose.subscription = self.create_subscription(
                PoseStamped,
                'pose',
                self._on_pose,
                qos_in,
                raw=True,
                qos_overriding_options=overridable,
            )
        self._wrench.subscription = self.create_subscription(
            WrenchStamped,
            'wrench',
            self._on_wrench,
            qos_in,
            raw=True,
            qos_overriding_options=overridable,
        )
        # latched: a subscriber that joins late gets the latest estimate (or, after a reset,
        # the m = 0 of "no estimate"), and only that
        latched = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._inertia_pub = self.create_publisher(InertiaStamped, 'inertia', latched)
        self._matrix_pub = self.create_publisher(Float64MultiArray, '~/pseudo_inertia', latched)
        self._bias_pub = self.create_publisher(WrenchStamped, '~/bias', latched)
        self._markers_pub = self.create_publisher(MarkerArray, '~/markers', latched)
        # the recorded wrench minus the bias and what the payload explains, one per input
        # wrench (computed only while someone subscribes, when a window brought new samples;
        # a window's worth goes out at a few times the input rate over the next callbacks,
        # not as one burst of a thousand messages)
        self._contact_pub = self.create_publisher(WrenchStamped, '~/contact_wrench', 1000)
        self._contact_queue = np.zeros(0, np.int64)  # wrench stamps waiting for it [ns]
        self.contacts_published = 0
        self._contact_out = np.zeros((0, 7))  # ready to publish: stamp, force, torque
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save', self._on_save)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # idle checks run on the steady clock: a replayed bag that ends stops /clock too
        self.create_timer(_IDLE_TICK, self._on_idle, clock=Clock(clock_type=ClockType.STEADY_TIME))
        pre = pipeline.preprocess
        sign = 'decided from the data' if pipeline.auto_sign else f'{pre.wrench_sign:+g}'
        self.get_logger().info(
            f'identifying from {self._pose.subscription.topic_name} and '
            f'{self._wrench.subscription.topic_name}: pose {self._pose.subscription.topic_name}'
            f' ({self._pose.silence[1]}), wrench {self._wrench.subscription.topic_name} '
            f'(geometry_msgs/WrenchStamped, {pre.wrench_frame} axes, sign {sign}, bias '
            f'{"estimated" if pipeline.estimator.bias else "zero"}); window '
            f'{pipeline.window:g} s; estimates on {self._inertia_pub.topic_name}'
        )
        if self.robot is not None and self.robot.model_error:
            self.get_logger().error(self.robot.model_error)
        resumed = self.identifier.restore()
        if resumed is not None:
            self._publish(resumed)

    def _log(self, level: str, message: str) -> None:
        # one call site per severity: rclpy binds a call site to its first severity and
        # raises at another (in a callback, that ended the node)
        if level == 'warning':
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _log_robot(self, line: str) -> None:
        """Log a line about the robot input, and its error if there is one."""
        assert self.robot is not None
        if self.robot.error:
            self.get_logger().error(f'{line}: {self.robot.error}')
        else:
            self.get_logger().info(line)

    @property
    def body_frame(self) -> str:
        """B: header.frame_id of the estimate."""
        if self.settings.body_frame:
            return self.settings.body_frame
        if self.robot is not None and self.robot.body:
            return self.robot.body
        return self._wrench_frame or _BODY

    def _on_description(self, raw: bytes) -> None:
        assert self.robot is not None
        refused = self.robot.receive_description(raw)
        if refused is not None:
            self.get_logger().error(refused)
            self._publish_diagnostics()

    def _on_parsed(self) -> None:
        assert self.robot is not None
        line = self.robot.take_parsed()
        if line is None:
            return
        if self.robot.model_error:
            self.get_logger().error(line)
        else:
            self._log_robot(line)
        self._publish_diagnostics()

    def destroy_node(self) -> None:
        if self.robot is not None:
            self.robot.close()
        super().destroy_node()

    # ------------------------------------------------------------------ parameters
    def _values(self, changes: list[Parameter] | None = None) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in PARAMETERS}
        for p in changes or []:
            if p.name in values:
                values[p.name] = p.value
        return values

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        try:
            pipeline, _ = settings_from(self._values(changes), output_dir=self.settings.output_dir)
            rate = self.identifier.pose_rate
            if rate is not None and pipeline.preprocess.cutoff > MAX_CUTOFF_RATIO * rate:
                raise ValueError(
                    f'Expected cutoff <= {MAX_CUTOFF_RATIO * rate:.0f} Hz ({MAX_CUTOFF_RATIO:g} '
                    f'x the pose rate, {rate:.0f} Hz), got {pipeline.preprocess.cutoff:g} Hz.'
                )
        except (ValueError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, changes: list[Parameter]) -> None:
        before = self.settings
        pipeline, self.settings = settings_from(self._values(), output_dir=before.output_dir)
        names = ', '.join(sorted(p.name for p in changes))
        if self.identifier.configure(pipeline):
            self.get_logger().info(f'{names} changed: sums, estimate and state file restarted')
            self._withdraw()
        elif self.robot is not None and (
            (before.base_frame, before.body_frame)
            != (self.settings.base_frame, self.settings.body_frame)
        ):
            # another chain: the poses so far were of another frame
            self.robot.configure(
                base_frame=self.settings.base_frame, body_frame=self.settings.body_frame
            )
            self.identifier.reset()
            self._published = self._matrices = 0
            self._log_robot(f'{names} changed: sums, estimate and state file restarted')
            self._withdraw()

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
        for i in inboxes:
            self.identifier.count_rejected(f'{i.kind}_too_large', i.too_large)
            i.too_large = 0
        ws, wv, bad, frame_id = self._wrench.decode_wrenches()
        self.identifier.count_rejected('wrench_undecodable', bad)
        if frame_id is not None and self._wrench_frame is None:
            self._wrench_frame = frame_id
        if self.robot is None:
            ps, pv, bad = self._pose.decode()
            self.identifier.count_rejected('pose_undecodable', bad)
            pose = PoseBatch(ps, pv[:, :3], pv[:, 3:])
        else:
            pose = self._joint_state_poses()
        forces, torques = wv[:, :3], wv[:, 3:]
        wrench = self.robot.wrench if self.robot is not None else None
        if wrench is not None and len(ws):
            forces, torques = wrench.apply(forces, torques)
        windows = self.identifier.windows
        try:
            estimates = self.identifier.push(pose, WrenchBatch(ws, forces, torques))
        except SettingsError as err:  # the data are dropped (counted); the node goes on
            self._settings_error(str(err))
            return
        self._error = ''
        for estimate in estimates:
            self._publish(estimate)
        self._withdraw()
        self._publish_contact(ws, new_samples=self.identifier.windows != windows)
        if self.identifier.windows != windows:
            self._publish_diagnostics()

    def _joint_state_poses(self) -> PoseBatch:
        """The joint states taken so far as poses of B (forward kinematics)."""
        robot = self.robot
        assert robot is not None
        raws, self._pose.raws = self._pose.raws, []
        stamps, groups, bad = decode_joint_states(raws)
        self.identifier.count_rejected('joint_state_undecodable', bad)
        if self._wrench_frame is not None:
            was = robot.error
            robot.set_sensor(self._wrench_frame)
            if robot.error and robot.error != was:
                self.get_logger().error(robot.error)
        error = robot.error
        pose = robot.push(stamps, groups)
        for cause, n in robot.take_rejected().items():
            self.identifier.count_rejected(cause, n)
        if robot.error and robot.error != error:
            self.get_logger().error(robot.error)
        return pose

    def _settings_error(self, reason: str) -> None:
        if reason != self._error:  # logged once per new problem
            self.get_logger().error(reason)
        self._error = reason
        self._publish_diagnostics()

    # ------------------------------------------------------------------ output
    def _withdraw(self) -> None:
        """When the pipeline's estimate no longer holds (a reset, a restart of the sums, a
        payload change), publish "no estimate" on the latched ``inertia``: an InertiaStamped
        with m = 0 (and zero COM and inertia), so that a subscriber joining later does not
        get the old payload."""
        reason = self.identifier.take_invalidation()
        if reason is None:
            return
        msg = InertiaStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.body_frame
        self._inertia_pub.publish(msg)  # every field 0: m = 0 means "no estimate"
        self._markers_pub.publish(_markers(shapes(None), msg.header))
        self.get_logger().info(f'estimate withdrawn ({reason}): m = 0 published on inertia')

    def _publish_contact(self, stamps: np.ndarray, *, new_samples: bool) -> None:
        """``~/contact_wrench`` for the wrench stamps known so far, once the filtered samples
        reach them (a filter delay later: computed when a window brought new ones); only
        while subscribed."""
        subscribed = self._contact_pub.get_subscription_count() > 0
        self.identifier.keep_recent = subscribed
        if not subscribed:
            self._contact_queue = self._contact_queue[:0]
            return
        queue = np.concatenate([self._contact_queue, stamps])
        contact = self.identifier.contact_wrench(queue) if new_samples else None
        if contact is None:  # nothing new, or no estimate that fits: nothing to take out
            self._contact_queue = _recent_stamps(queue)
        else:
            ready = np.all(np.isfinite(contact), axis=1)
            force, torque = contact[ready, :3], contact[ready, 3:]
            moved = self.robot.wrench if self.robot is not None else None
            if moved is not None and len(force):
                force, torque = moved.back(force, torque)  # in the sensor's own axes
            self._contact_queue = _recent_stamps(queue[~ready])
            rows = np.column_stack([queue[ready], force, torque])
            self._contact_out = np.concatenate([self._contact_out, rows])
        out = self._contact_out
        n = max(_CONTACT_BURST, 4 * len(stamps))
        now, self._contact_out = out[:n], out[n:]
        frame = self._wrench_frame or self.body_frame
        for row in now.tolist():
            msg = WrenchStamped()
            msg.header.stamp = _time_msg(int(row[0]))
            msg.header.frame_id = frame
            w = msg.wrench
            w.force.x, w.force.y, w.force.z = row[1:4]
            w.torque.x, w.torque.y, w.torque.z = row[4:7]
            self._contact_pub.publish(msg)
        self.contacts_published += len(now)

    def _publish(self, estimate: Estimate) -> None:
        params = estimate.parameters
        header = Header(stamp=_time_msg(estimate.stamp), frame_id=self.body_frame)
        drawn = estimate_shapes(params, estimate.uncertainty, estimate.Z)
        self._markers_pub.publish(_markers(drawn, header))  # every estimate, withheld too
        if params is not None and not estimate.withheld:
            msg = InertiaStamped()
            msg.header.stamp = _time_msg(estimate.stamp)
            msg.header.frame_id = self.body_frame
            report.fill_inertia(msg.inertia, params)
            self._inertia_pub.publish(msg)
            self._published += 1
        matrix = Float64MultiArray()
        matrix.layout.dim = [
            MultiArrayDimension(label='row', size=4, stride=16),
            MultiArrayDimension(label='column', size=4, stride=4),
        ]
        matrix.layout.data_offset = 0
        matrix.data = [float(x) for x in estimate.H.reshape(-1)]
        self._matrix_pub.publish(matrix)
        self._matrices += 1
        if estimate.bias is not None:
            # in the recorded wrench's own frame and axes, as the diagnostics (report.Frames)
            moved = self.robot.wrench if self.robot is not None else None
            force, torque = report.in_wrench_frame(estimate.bias, moved)
            bias = WrenchStamped()
            bias.header.stamp = _time_msg(estimate.stamp)
            bias.header.frame_id = self._wrench_frame or self.body_frame
            f, t = bias.wrench.force, bias.wrench.torque
            f.x, f.y, f.z = (float(v) for v in force)
            t.x, t.y, t.z = (float(v) for v in torque)
            self._bias_pub.publish(bias)

    @property
    def received(self) -> tuple[int, int]:
        """Pose and wrench messages taken from the subscriptions since the last reset."""
        return self._pose.received, self._wrench.received

    def status(self) -> DiagnosticStatus:
        """The diagnostic status of the identification (also published on /diagnostics)."""
        moved = self.robot.wrench if self.robot is not None else None
        status = report.node_status(
            self.identifier,
            counts={
                'published': self._published,
                'matrices': self._matrices,
                'contacts': self.contacts_published,
                'pose': self._pose.received,
                'wrench': self._wrench.received,
            },
            max_condition=self.settings.max_condition,
            silent={i.kind: i.silence for i in (self._pose, self._wrench)},
            error=self._error or (self.robot.error if self.robot is not None else ''),
            inputs=[
                *(self.robot.values() if self.robot is not None else ()),
                ('output dir', self.settings.output_dir),
            ],
            frames=report.Frames(self.body_frame, self._wrench_frame or self.body_frame, moved),
        )
        return DiagnosticStatus(
            level=_LEVELS[status.level],
            name=STATUS_NAME,
            message=status.message,
            hardware_id=self.body_frame,
            values=[KeyValue(key=k, value=v) for k, v in status.values],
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
        if (
            flush_after > 0
            and now - self._last_message >= flush_after
            and self.identifier.needs_flush
        ):
            try:
                estimate = self.identifier.flush()
            except SettingsError as err:  # as in _on_input: counted, said, the node goes on
                self._settings_error(str(err))
                return
            if estimate is not None:
                self._publish(estimate)
            self._publish_diagnostics()
        elif now - self._last_diagnostics >= _DIAGNOSTICS_PERIOD:
            self._publish_diagnostics()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        for inbox in (self._pose, self._wrench):
            inbox.raws.clear()
        if self.robot is not None:
            self.robot.drop_held()
        response.message = self.identifier.reset()
        response.success = True
        self._published = self._matrices = 0
        self._withdraw()
        self.get_logger().info(f'reset: {response.message}')
        self._publish_diagnostics()
        return response

    def _on_save(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Write the current estimate as URDF, ros2_control YAML and JSON."""
        response.success, response.message = self.save_estimate()
        if response.success:  # (one call site per severity: see _log)
            self.get_logger().info(f'save: {response.message}')
        else:
            self.get_logger().warning(f'save: {response.message}')
        return response

    def save_estimate(self) -> tuple[bool, str]:
        """(saved, what was written or why not): ``<prefix>.urdf``, ``.yaml``, ``.json`` of
        the current estimate, the prefix in ``output_dir``
        (:func:`fayet_ros.pipeline.saving.save_prefix`: ``save_path``, or named after the state
        file or this node)."""
        estimate = self.identifier.estimate
        if estimate is None or estimate.parameters is None:
            return False, f'no estimate to save ({self.identifier.no_estimate})'
        if estimate.withheld:
            return False, f'not identified yet ({", ".join(estimate.withheld)}): nothing saved'
        robot = self.robot
        texts = report.saved_texts(
            estimate,
            self.identifier.settings,
            link_name=self.settings.link_name,
            sensor_frame=self._wrench_frame or self.body_frame,
            world_frame=robot.poses.chain.base if robot and robot.poses else 'world',
            sensor_in_body=robot.wrench.X if robot and robot.wrench else None,
        )
        output_dir = self.settings.output_dir
        name = self.get_fully_qualified_name().strip('/').replace('/', '_')
        prefix = f'{output_dir}/{name}'
        try:
            prefix = saving.save_prefix(
                self.settings.save_path,
                output_dir=output_dir,
                state_file=self.identifier.state_path or '',
                node_name=name,
            )
            written = saving.write_files(prefix, texts, output_dir=output_dir)
        except saving.SaveError as err:
            return False, f'nothing saved: {err}'
        except OSError as err:
            where = f' ({err.filename})' if err.filename else ''
            return False, f'cannot write {prefix}.*: {err.strerror or err}{where}'
        return True, f'wrote {", ".join(written[:-1])} and {written[-1]}'

    def save_state_on_exit(self) -> tuple[bool, str] | None:
        """A clean shutdown: what is buffered goes into the sums and the state file is saved
        (:meth:`Identifier.save_on_exit`); publishes and logs nothing (the ROS context may be
        shut down already)."""
        return self.identifier.save_on_exit()


_USAGE = """usage: fayet_node [--ros-args -r pose:=TOPIC -r wrench:=TOPIC -p NAME:=VALUE ...]

Live identification of a payload's mass, centre of mass and inertia from PoseStamped
(pose) and WrenchStamped (wrench) topics, or with -p pose_source:=joint_states from
JointState (joint_states) and the URDF (robot_description or -p urdf_file:=FILE); publishes
inertia, ~/pseudo_inertia and /diagnostics, and offers ~/reset. Parameters:
"""


def _usage() -> str:
    lines = [_USAGE]
    for name, (default, descriptor) in PARAMETERS.items():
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
    stop: list[int] = []  # the signals that came

    def on_signal(signum: int, frame: Any) -> None:
        stop.append(signum)

    # rclpy's own SIGINT/SIGTERM handler shuts the context down from the signal, under a
    # callback that may still be running and before the node is destroyed: segfaults at the
    # stop (one in destroy_subscription) were seen in 2 of some 40 runs of the tests over
    # DDS. Here the signal only ends the spin loop (within _STOP_POLL), and the node is
    # saved and destroyed while the context is valid, then the context shut down.
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        try:
            node = FayetNode()
        except Exception as err:  # noqa: BLE001 - a bad parameter given on the command line
            print(f'error: {err}', file=sys.stderr)
            return 1
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=_STOP_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # a normal end
    finally:
        if node is not None:
            saved = node.save_state_on_exit()
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
            if saved is not None:
                if saved[0]:
                    node.get_logger().info(saved[1])
                else:
                    node.get_logger().warning(saved[1])
        if executor is not None:
            executor.shutdown(timeout_sec=0.0)
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


if __name__ == '__main__':
    sys.exit(main())
