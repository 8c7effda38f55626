"""What ``fayet_node`` publishes, and how each message is filled: the estimate (``inertia``,
``~/pseudo_inertia``, ``~/bias``, ``~/markers``, all latched), "no estimate" when it is
withdrawn, ``~/contact_wrench`` per input wrench (``contact_filter: causal``: as the
node takes each wrench, :mod:`fayet_ros.pipeline.contact`; ``smoothed``: a filter delay later, from
the filtered samples), and ``/diagnostics``. The node decides when;
the frames come from it (B for the estimate, the wrench's own frame for the bias and the
contact wrench).
"""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import InertiaStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from fayet_ros.bag.cdr import encode_stamped
from fayet_ros.core.stamps import NS
from fayet_ros.pipeline.contact import ContactCompensator
from fayet_ros.pipeline.estimate import Estimate
from fayet_ros.pipeline.identifier import Identifier
from fayet_ros.preprocess.batches import PoseBatch, WrenchBatch
from fayet_ros.report.markers import Shape, estimate_shapes, shapes
from fayet_ros.report.messages import fill_inertia
from fayet_ros.report.status import Status, in_wrench_frame
from fayet_ros.robot.live import LiveJointStates

__all__ = ['Publishers', 'LATCHED', 'time_msg', 'markers_msg', 'status_msg']

# a subscriber that joins late gets the latest message (the estimate, or after a reset the
# m = 0 of "no estimate"), and only that
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
_CONTACT_WAIT = 5_000_000_000  # ns a wrench stamp waits for its contact wrench, at most
_CONTACT_BURST = 50  # contact wrenches published per callback at least
_LEVELS = {
    'OK': DiagnosticStatus.OK,
    'WARN': DiagnosticStatus.WARN,
    'ERROR': DiagnosticStatus.ERROR,
}


def time_msg(stamp_ns: int) -> Time:
    sec, nsec = divmod(int(stamp_ns), NS)
    return Time(sec=int(sec), nanosec=int(nsec))


def _sensor_axes(contact: np.ndarray, robot: LiveJointStates | None) -> np.ndarray:
    """Contact wrenches (n, 6: force, torque in B) in the sensor's own axes when the wrench
    was moved from its frame into B."""
    moved = robot.wrench if robot is not None else None
    if moved is None or not len(contact):
        return contact
    force, torque = moved.back(contact[:, :3], contact[:, 3:])
    return np.column_stack([force, torque])


def markers_msg(drawn: list[Shape], header: Header) -> MarkerArray:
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


def status_msg(status: Status, *, name: str, hardware_id: str) -> DiagnosticStatus:
    """The node's status (:func:`fayet_ros.report.status.node_status`) as a message."""
    return DiagnosticStatus(
        level=_LEVELS[status.level],
        name=name,
        message=status.message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in status.values],
    )


def _recent_stamps(stamps: np.ndarray) -> np.ndarray:
    """The stamps within _CONTACT_WAIT of the newest (older ones will never be reached)."""
    return stamps[stamps >= stamps.max() - _CONTACT_WAIT] if stamps.size else stamps


class Publishers:
    """The node's publishers, and what it has published since the last reset
    (``published`` on ``inertia``, ``matrices`` on ``~/pseudo_inertia``; ``contacts`` since
    it started)."""

    def __init__(self, node: Node) -> None:
        self.inertia = node.create_publisher(InertiaStamped, 'inertia', LATCHED)
        self.matrix = node.create_publisher(Float64MultiArray, '~/pseudo_inertia', LATCHED)
        self.bias = node.create_publisher(WrenchStamped, '~/bias', LATCHED)
        self.markers = node.create_publisher(MarkerArray, '~/markers', LATCHED)
        # the recorded wrench minus the bias and what the payload explains, one per input
        # wrench (computed only while someone subscribes, when a window brought new samples;
        # a window's worth goes out at a few times the input rate over the next callbacks,
        # not as one burst of a thousand messages)
        self.contact = node.create_publisher(WrenchStamped, '~/contact_wrench', 1000)
        self.diagnostics = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.published = 0
        self.matrices = 0
        self.contacts = 0
        self._contact_queue = np.zeros(0, np.int64)  # wrench stamps waiting for it [ns]
        # ready to publish: the stamps apart (int64 ns: a float64 would round them by 256 ns)
        self._contact_stamps = np.zeros(0, np.int64)
        self._contact_out = np.zeros((0, 6))  # force, torque
        self._compensator: ContactCompensator | None = None  # contact_filter: causal

    def estimate(
        self, estimate: Estimate, *, frame: str, wrench_frame: str, robot: LiveJointStates | None
    ) -> None:
        """Every estimate on ``~/markers`` and ``~/pseudo_inertia``, and on ``~/bias`` when
        the bias is estimated; on ``inertia`` only when nothing is withheld."""
        params = estimate.parameters
        header = Header(stamp=time_msg(estimate.stamp), frame_id=frame)
        drawn = estimate_shapes(params, estimate.uncertainty, estimate.Z)
        self.markers.publish(markers_msg(drawn, header))  # every estimate, withheld too
        if params is not None and not estimate.withheld:
            msg = InertiaStamped()
            msg.header.stamp = time_msg(estimate.stamp)
            msg.header.frame_id = frame
            fill_inertia(msg.inertia, params)
            self.inertia.publish(msg)
            self.published += 1
        matrix = Float64MultiArray()
        matrix.layout.dim = [
            MultiArrayDimension(label='row', size=4, stride=16),
            MultiArrayDimension(label='column', size=4, stride=4),
        ]
        matrix.layout.data_offset = 0
        matrix.data = [float(x) for x in estimate.H.reshape(-1)]
        self.matrix.publish(matrix)
        self.matrices += 1
        if estimate.bias is not None:
            # in the recorded wrench's own frame and axes, as the diagnostics (status.Frames)
            moved = robot.wrench if robot is not None else None
            force, torque = in_wrench_frame(estimate.bias, moved)
            bias = WrenchStamped()
            bias.header.stamp = time_msg(estimate.stamp)
            bias.header.frame_id = wrench_frame
            f, t = bias.wrench.force, bias.wrench.torque
            f.x, f.y, f.z = (float(v) for v in force)
            t.x, t.y, t.z = (float(v) for v in torque)
            self.bias.publish(bias)

    def withdrawn(self, stamp: Any, frame: str) -> None:
        """ "No estimate" on the latched ``inertia``: an InertiaStamped with m = 0 (and zero
        COM and inertia), so that a subscriber joining later does not get the old payload;
        the markers deleted."""
        msg = InertiaStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = frame
        self.inertia.publish(msg)  # every field 0: m = 0 means "no estimate"
        self.markers.publish(markers_msg(shapes(None), msg.header))

    def contact_now(
        self,
        identifier: Identifier,
        pose: PoseBatch,
        wrench: WrenchBatch,
        *,
        delay: float,
        frame: str,
        robot: LiveJointStates | None,
    ) -> None:
        """``contact_filter: causal``: ``~/contact_wrench`` for each of the wrenches just
        taken (stamps, forces, torques in B), at once, from the poses so far (``pose``:
        stamps, positions, quaternions of B, those just taken included); only while
        subscribed, and while the estimate fits."""
        identifier.keep_recent = False
        if self.contact.get_subscription_count() == 0:
            self._compensator = None  # its poses would be stale when someone subscribes
            return
        pre = identifier.settings.preprocess
        comp = self._compensator
        if comp is None or (comp.delay, tuple(comp.gravity), comp.max_gap) != (
            delay, pre.gravity, pre.max_gap,
        ):  # fmt: skip
            comp = self._compensator = ContactCompensator(
                delay=delay, gravity=pre.gravity, max_gap=pre.max_gap
            )
        comp.add_poses(*pose)
        est = identifier.estimate
        stamps, forces, torques = wrench
        if (
            est is None
            or est.fit is None
            or not est.fit.ok
            or pre.wrench_frame != 'body'
            or not stamps.size
        ):
            return
        contact = comp.contact(
            stamps, forces, torques, est.Z, sign=est.wrench_sign,
            time_offset=est.time_offset or 0.0,
        )  # fmt: skip
        ready = np.isfinite(contact).all(axis=1)
        self._send_contacts(stamps[ready], _sensor_axes(contact[ready], robot), frame)

    def contact_wrench(
        self,
        identifier: Identifier,
        stamps: np.ndarray,
        *,
        new_samples: bool,
        frame: str,
        robot: LiveJointStates | None,
    ) -> None:
        """``contact_filter: smoothed``: ``~/contact_wrench`` for the wrench stamps known so
        far, once the filtered samples reach them (a filter delay later: computed when a
        window brought new ones); only while subscribed."""
        subscribed = self.contact.get_subscription_count() > 0
        identifier.keep_recent = subscribed
        if not subscribed:
            self._contact_queue = self._contact_queue[:0]
            return
        queue = np.concatenate([self._contact_queue, stamps])
        contact = identifier.contact_wrench(queue) if new_samples else None
        if contact is None:  # nothing new, or no estimate that fits: nothing to take out
            self._contact_queue = _recent_stamps(queue)
        else:
            ready = np.all(np.isfinite(contact), axis=1)
            self._contact_queue = _recent_stamps(queue[~ready])
            self._contact_stamps = np.concatenate([self._contact_stamps, queue[ready]])
            rows = _sensor_axes(contact[ready], robot)
            self._contact_out = np.concatenate([self._contact_out, rows])
        n = max(_CONTACT_BURST, 4 * len(stamps))
        now, self._contact_out = self._contact_out[:n], self._contact_out[n:]
        now_stamps, self._contact_stamps = self._contact_stamps[:n], self._contact_stamps[n:]
        self._send_contacts(now_stamps, now, frame)

    def _send_contacts(self, stamps: np.ndarray, rows: np.ndarray, frame: str) -> None:
        """One ``~/contact_wrench`` per row (force, torque), serialized at once (a message
        object per row costs several times more in Python)."""
        n = len(rows)
        if not n:
            return
        data, size = encode_stamped(stamps.astype(np.int64), rows, frame, 'wrench')
        for at in range(0, n * size, size):
            self.contact.publish(data[at : at + size])
        self.contacts += n

    def status(self, status: DiagnosticStatus, stamp: Any) -> None:
        """One status on ``/diagnostics``."""
        msg = DiagnosticArray()
        msg.header.stamp = stamp
        msg.status = [status]
        self.diagnostics.publish(msg)
