"""``fayet_node``: live identification of a payload's inertia from pose and wrench topics.

The node is wiring around :class:`fayet_ros.pipeline.identifier.Identifier` (the same pipeline as
``fayet_identify``): its parameters, subscriptions, publishers, timers and services. A timer
takes the serialized input (:mod:`fayet_ros.ros.intake`) and pushes it in batches into the
pipeline, which cuts it into windows of data time and returns an estimate per window.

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
  identification`` (:func:`fayet_ros.report.status.node_status`): WARN while parts are withheld (it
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

Input: both subscriptions are best-effort (they match best-effort and reliable publishers;
``qos_overrides./wrench.subscription.reliability:=reliable``, likewise for the pose or joint
states, makes one reliable) and keep the last ``queue_depth`` messages, serialized (one above
``max_message_size`` dropped undecoded, counted ``*_too_large``). They never wake the
executor: a timer takes what is queued every ``_TAKE_PERIOD`` (``_CONTACT_TAKE_PERIOD``
while a causal ``~/contact_wrench`` is subscribed, published at the take) and pushes it
every ``_PUSH_PERIOD``. Publishing: :mod:`fayet_ros.ros.publishers`; ``~/save``:
:mod:`fayet_ros.ros.save`.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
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
from rclpy.qos import HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fayet_ros.bag import cdr
from fayet_ros.pipeline.config import SettingsError
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.pipeline.parameters import PARAMETERS, node_usage, settings_from
from fayet_ros.pipeline.settings_table import Param
from fayet_ros.preprocess.stages.fir import MAX_CUTOFF_RATIO
from fayet_ros.report.status import Frames, node_status
from fayet_ros.robot.live import LiveJointStates
from fayet_ros.ros.inbox import Inbox, PolledGroup
from fayet_ros.ros.intake import NO_POSES, NO_WRENCHES, Intake
from fayet_ros.ros.publishers import LATCHED, Publishers, status_msg
from fayet_ros.ros.save import save_estimate

__all__ = ['FayetNode', 'main']

NODE_NAME = 'fayet_node'
STATUS_NAME = 'fayet_node: identification'

_DIAGNOSTICS_PERIOD = 1.0  # s of wall time between diagnostics when no window completes
_IDLE_TICK = 0.1  # s of wall time between idle checks
_TAKE_PERIOD = 0.04  # s of wall time between two takes of the inputs (each wakes the executor)
_CONTACT_TAKE_PERIOD = 0.01  # s: the take's period while a causal contact wrench is wanted
_PUSH_PERIOD = 0.1  # s of wall time the input taken is held before it enters the pipeline
_STOP_POLL = 0.1  # s of wall time: longest wait of the spin loop (a signal ends it then)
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


class FayetNode(Node):
    """The live identification node (see the module docstring for topics and words).

    ``identifier``: the pipeline (its ``estimator``, ``preprocessor``, ``estimate``);
    ``outputs``: the publishers."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        for name, (default, descriptor) in PARAMETERS.items():
            self.declare_parameter(name, default, _descriptor(descriptor))
        pipeline, self.settings = settings_from(self._values())
        self.identifier = Identifier(pipeline, log=self._log)
        self._last_message = time.monotonic()
        self._last_diagnostics = -math.inf
        self._error = ''  # a settings error the data showed (the diagnostics say it)
        self.robot: LiveJointStates | None = None
        self._pushed_at = time.monotonic()
        self._windows_seen = 0  # identifier.windows at the last contact wrench
        self._subscribe(self.get_parameter('queue_depth').value)
        self.intake = Intake(
            self._pose, self._wrench, identifier=self.identifier, robot=self.robot,
            error=self.get_logger().error,
        )  # fmt: skip
        self.outputs = Publishers(self)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/save', self._on_save)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        # one timer takes the input and checks for idleness (each wake-up of the executor
        # costs), on the steady clock: a replayed bag that ends stops /clock too
        self._idle_checked = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._tick = self.create_timer(_TAKE_PERIOD, self._on_tick, clock=steady)
        self._tick_period = int(_TAKE_PERIOD * 1e9)
        self._log_start()
        if self.robot is not None and self.robot.model_error:
            self.get_logger().error(self.robot.model_error)
        resumed = self.identifier.restore()
        if resumed is not None:
            self._publish(resumed)

    def _subscribe(self, depth: int) -> None:
        """The inputs: ``wrench``, and ``pose`` or (``pose_source: joint_states``) the joint
        states and the robot's description, each into an inbox of serialized messages."""
        limit = self.settings.max_message_size
        qos_in = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        # the inputs' reliability can be set at start-up as in rclcpp nodes:
        # -p qos_overrides./wrench.subscription.reliability:=reliable (a reliable
        # subscription does not match best-effort publishers, and has lost messages resent)
        overridable = QoSOverridingOptions([QoSPolicyKind.RELIABILITY])
        self._drain_limit = depth
        polled = PolledGroup()  # taken by _on_take, never by the executor
        if self.settings.pose_source == 'joint_states':
            # the pose inbox takes JointState messages; they are decoded by layout
            self._pose = Inbox('joint_state', 0, JointState, list, limit)
            pose_type, pose_topic = JointState, 'joint_states'
            self.robot = self._robot(hold=depth)
        else:
            self._pose = Inbox('pose', 7, PoseStamped, cdr.pose_floats, limit)
            pose_type, pose_topic = PoseStamped, 'pose'
        self._wrench = Inbox('wrench', 6, WrenchStamped, cdr.wrench_floats, limit)
        self._pose.subscription = self.create_subscription(
            pose_type, pose_topic, _untaken, qos_in, callback_group=polled,
            raw=True, qos_overriding_options=overridable,
        )  # fmt: skip
        if self.robot is not None:
            if self.settings.urdf_file:
                self._log_robot(f'robot description from {self.settings.urdf_file}')
            else:
                self.create_subscription(
                    String, 'robot_description', self._on_description, LATCHED, raw=True
                )
        self._wrench.subscription = self.create_subscription(
            WrenchStamped, 'wrench', _untaken, qos_in, callback_group=polled,
            raw=True, qos_overriding_options=overridable,
        )  # fmt: skip

    def _robot(self, *, hold: int) -> LiveJointStates:
        """The pose source of ``pose_source: joint_states``; descriptions are parsed on a
        thread of its own, which wakes the executor here when one is parsed."""
        parsed = self.create_guard_condition(self._on_parsed)
        return LiveJointStates(
            urdf_file=self.settings.urdf_file,
            base_frame=self.settings.base_frame,
            body_frame=self.settings.body_frame,
            hold=hold,
            description_limit=self.settings.max_description_size,
            decode=lambda raw: deserialize_message(raw, String).data,
            notify=parsed.trigger,
        )

    def _log_start(self) -> None:
        pipeline = self.identifier.settings
        pre = pipeline.preprocess
        sign = 'decided from the data' if pipeline.auto_sign else f'{pre.wrench_sign:+g}'
        pose = self._pose.subscription.topic_name
        wrench = self._wrench.subscription.topic_name
        self.get_logger().info(
            f'identifying from {pose} and {wrench}: pose {pose} ({self._pose.silence[1]}), '
            f'wrench {wrench} (geometry_msgs/WrenchStamped, {pre.wrench_frame} axes, sign '
            f'{sign}, bias {"estimated" if pipeline.estimator.bias else "zero"}); window '
            f'{pipeline.window:g} s; estimates on {self.outputs.inertia.topic_name}'
        )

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
        return self.intake.wrench_frame or _BODY

    @property
    def wrench_frame(self) -> str:
        """The frame of the recorded wrench (its bias, the contact wrench)."""
        return self.intake.wrench_frame or self.body_frame

    @property
    def contacts_published(self) -> int:
        """Messages published on ``~/contact_wrench`` since the node started."""
        return self.outputs.contacts

    def _on_description(self, raw: bytes) -> None:
        assert self.robot is not None
        refused = self.robot.receive_description(raw)
        if refused is not None:
            self.get_logger().error(refused)
            self._publish_diagnostics()

    def _on_parsed(self) -> None:
        assert self.robot is not None
        if self.intake.holding:  # what was taken before goes in with the chain it came with
            self._on_input(push=True)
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
        if self.intake.holding:  # what was taken before the change goes in as it came
            self._on_input(push=True)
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
            self.outputs.published = self.outputs.matrices = 0
            self._log_robot(f'{names} changed: sums, estimate and state file restarted')
            self._withdraw()

    # ------------------------------------------------------------------ input
    def _on_tick(self) -> None:
        self._on_take()
        # a causal ~/contact_wrench subscriber waits for the take: it is taken more often
        fast = (
            self.settings.contact_filter == 'causal'
            and self.outputs.contact.get_subscription_count() > 0
        )
        period = int((_CONTACT_TAKE_PERIOD if fast else _TAKE_PERIOD) * 1e9)
        if self._tick_period != period:
            self._tick.timer_period_ns = self._tick_period = period
        now = time.monotonic()
        if now - self._idle_checked >= _IDLE_TICK:
            self._idle_checked = now
            self._on_idle()

    def _on_take(self) -> None:
        """Take what the input subscriptions queued."""
        limit = self._drain_limit
        took = self.intake.take(limit)
        if took:
            self._last_message = time.monotonic()
        if took or (self.intake.holding and time.monotonic() - self._pushed_at >= _PUSH_PERIOD):
            self._on_input()

    def _on_input(self, *, push: bool = False) -> None:
        """The messages just taken held; every ``_PUSH_PERIOD`` (or ``push``) what is held
        goes into the pipeline, and the estimates of the windows it completes are published.
        Decoded at once only while ``~/contact_wrench`` has a subscriber (else when pushed):
        the causal contact wrench of each wrench taken goes out before the pipeline's work."""
        pose, wrench = NO_POSES, NO_WRENCHES
        causal = self.settings.contact_filter == 'causal'
        if self.outputs.contact.get_subscription_count() > 0:
            pose, wrench = self.intake.decode(kinematics=causal)
        if causal:  # from the poses so far
            self.outputs.contact_now(
                self.identifier, pose, wrench, delay=self.settings.contact_delay,
                frame=self.wrench_frame, robot=self.robot,
            )  # fmt: skip
        if push or time.monotonic() - self._pushed_at >= _PUSH_PERIOD:
            if not self._push_held():  # a settings error: the data are dropped (counted)
                return
        # windows processed since the last call (by this push or another: see status)
        new_samples = self.identifier.windows != self._windows_seen
        self._windows_seen = self.identifier.windows
        if not causal:
            self.outputs.contact_wrench(
                self.identifier, wrench.stamps, new_samples=new_samples,
                frame=self.wrench_frame, robot=self.robot,
            )  # fmt: skip
        if new_samples:
            self._publish_diagnostics()

    def _push_held(self) -> bool:
        """What is held into the pipeline, the estimates of the windows it completes
        published; False on a settings error (said; the data are counted and dropped)."""
        self._pushed_at = time.monotonic()
        if not self.intake.holding:
            return True
        pose, wrench = self.intake.batches()
        try:
            estimates = self.identifier.push(pose, wrench)
        except SettingsError as err:  # the data are dropped (counted); the node goes on
            self._settings_error(str(err))
            return False
        self._error = ''
        for estimate in estimates:
            self._publish(estimate)
        self._withdraw()
        return True

    def _settings_error(self, reason: str) -> None:
        if reason != self._error:  # logged once per new problem
            self.get_logger().error(reason)
        self._error = reason
        self._publish_diagnostics()

    # ------------------------------------------------------------------ output
    def _withdraw(self) -> None:
        """When the pipeline's estimate no longer holds (a reset, a restart of the sums, a
        payload change), publish "no estimate" on the latched ``inertia``."""
        reason = self.identifier.take_invalidation()
        if reason is None:
            return
        self.outputs.withdrawn(self.get_clock().now().to_msg(), self.body_frame)
        self.get_logger().info(f'estimate withdrawn ({reason}): m = 0 published on inertia')

    def _publish(self, estimate: Estimate) -> None:
        self.outputs.estimate(
            estimate, frame=self.body_frame, wrench_frame=self.wrench_frame, robot=self.robot
        )

    @property
    def received(self) -> tuple[int, int]:
        """Pose and wrench messages taken from the subscriptions since the last reset."""
        return self._pose.received, self._wrench.received

    def status(self) -> DiagnosticStatus:
        """The diagnostic status of the identification (also published on /diagnostics),
        of every message taken (what is held goes into the pipeline first)."""
        if self.intake.holding:
            self._push_held()
        moved = self.robot.wrench if self.robot is not None else None
        status = node_status(
            self.identifier,
            counts={
                'published': self.outputs.published,
                'matrices': self.outputs.matrices,
                'contacts': self.outputs.contacts,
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
            frames=Frames(self.body_frame, self.wrench_frame, moved),
        )
        return status_msg(status, name=STATUS_NAME, hardware_id=self.body_frame)

    def _publish_diagnostics(self) -> None:
        self.outputs.status(self.status(), self.get_clock().now().to_msg())
        self._last_diagnostics = time.monotonic()

    # ------------------------------------------------------------------ timers, services
    def _on_idle(self) -> None:
        now = time.monotonic()
        flush_after = self.settings.flush_after
        silent = flush_after > 0 and now - self._last_message >= flush_after
        if silent and self.intake.holding:  # the held end first
            self._on_input(push=True)
        if silent and self.identifier.needs_flush:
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
        self.intake.drop()
        if self.robot is not None:
            self.robot.drop_held()
        response.message = self.identifier.reset()
        self._windows_seen = 0
        response.success = True
        self.outputs.published = self.outputs.matrices = 0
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
        """(saved, what was written or why not): :func:`fayet_ros.ros.save.save_estimate`
        of the current estimate, named after this node when nothing else names it."""
        return save_estimate(
            self.identifier,
            self.settings,
            robot=self.robot,
            sensor_frame=self.wrench_frame,
            node_name=self.get_fully_qualified_name().strip('/').replace('/', '_'),
        )

    def save_state_on_exit(self) -> tuple[bool, str] | None:
        """A clean shutdown: what is buffered goes into the sums and the state file is saved
        (:meth:`Identifier.save_on_exit`); publishes and logs nothing (the ROS context may be
        shut down already)."""
        if self.intake.holding:
            pose, wrench = self.intake.batches()
            try:
                self.identifier.push(pose, wrench)
            except SettingsError:
                pass  # counted by the pipeline; the sums are saved as they are
        return self.identifier.save_on_exit()


def _untaken(raw: bytes) -> None:
    """The callback of the input subscriptions, never called (:class:`PolledGroup`)."""


def main(args: list[str] | None = None) -> int:
    """Console entry ``fayet_node``: spin the node until Ctrl-C or SIGTERM (exit status 0).

    ``args``: the command-line arguments after the program name (default ``sys.argv[1:]``).
    """
    argv = [NODE_NAME, *(sys.argv[1:] if args is None else args)]
    extra = rclpy.utilities.remove_ros_args(argv)[1:]
    if any(a in ('-h', '--help') for a in extra):
        print(node_usage())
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
    # callback that may still be running and before the node is destroyed (a crash at the
    # stop); here the signal only ends the spin loop (within _STOP_POLL), and the node is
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
