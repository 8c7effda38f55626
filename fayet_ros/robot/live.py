"""The live node's pose source from joint states, ROS-free: the robot model, the chain, the
joint states held until both are known, and what went wrong, in words.

``fayet_node`` with ``pose_source: joint_states`` decodes its ``joint_states`` messages into
arrays (stamps and :class:`fayet_ros.bag.cdr.JointStateGroup` s) and pushes them here; this gives
the poses of B in W (:class:`fayet_ros.robot.model.JointStatePoses`) for the pipeline. The model
comes from ``urdf_file`` at the start or from each ``robot_description`` message (a new
description replaces the old one); B is ``body_frame`` or, when that is '', the wrench's
frame (:meth:`LiveJointStates.set_sensor`), and the wrench is moved from the sensor's frame
into B (``wrench``). Until the model and the sensor's frame are known, up to ``hold``
messages are kept (the oldest dropped beyond that, counted as
``joint_state_no_robot_model``); with a model that does not parse or a chain that cannot be
made, messages are rejected at once (``joint_state_no_robot_model``, ``joint_state_no_chain``).

Bad input never raises: ``error`` says in one line why no pose can be made (a description
that does not parse, a frame that is not in it, joint states without a joint of the chain)
and the node reports it (a diagnostics ERROR) while rejected messages are counted by cause.

Descriptions from the network are bounded (:meth:`LiveJointStates.receive_description`): one
above ``description_limit`` bytes (serialized) is refused unread; one equal to the last is
ignored; the others are decoded, parsed and their tree checked by :class:`DescriptionParser`
on a thread of its own (a URDF of a few MB takes seconds), newest first: one still waiting
when a newer comes, or parsed when a newer waits, is dropped (``superseded``). The result is
taken on the caller's thread (:meth:`LiveJointStates.take_parsed`), where the chain is made.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fayet_ros.bag.cdr import JointStateGroup
from fayet_ros.core.transforms import WrenchTransform
from fayet_ros.preprocess.batches import PoseBatch
from fayet_ros.robot.model import JointStatePoses, RobotError, RobotModel
from fayet_ros.robot.urdf import load_urdf, parse_urdf

__all__ = ['LiveJointStates', 'DescriptionParser', 'Parsed']

_EMPTY = PoseBatch(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
_SOURCE = 'robot_description'


class Parsed(NamedTuple):
    """A parsed description: the model, or why there is none ('' = a model)."""

    model: RobotModel | None
    error: str


def parse_description(text: str) -> Parsed:
    try:
        return Parsed(parse_urdf(text, source=_SOURCE), '')
    except RobotError as err:
        return Parsed(None, str(err))


class DescriptionParser:
    """Serialized descriptions decoded (``decode``: bytes -> text; any exception is a refusal)
    and parsed on a thread of its own, newest first (module docstring). ``notify`` is called
    from that thread when a result can be taken (thread-safe: a guard condition's trigger)."""

    def __init__(self, *, decode: Callable[[bytes], str], notify: Callable[[], None]) -> None:
        self._decode, self._notify = decode, notify
        self._lock = threading.Condition()
        self._pending: bytes | None = None
        self._result: Parsed | None = None
        self._closed = False
        self.busy = False  # a description is being parsed
        self.superseded = 0
        self._thread = threading.Thread(target=self._run, name=_SOURCE, daemon=True)
        self._thread.start()

    def submit(self, raw: bytes) -> None:
        """Parse this one next (one still waiting is dropped)."""
        with self._lock:
            if self._pending is not None:
                self.superseded += 1
            self._pending = raw
            self._lock.notify()

    @property
    def working(self) -> bool:
        """A description is being parsed or waits to be."""
        with self._lock:
            return self.busy or self._pending is not None

    def take(self) -> Parsed | None:
        """The newest result, once (None: none since the last call)."""
        with self._lock:
            result, self._result = self._result, None
            return result

    def close(self) -> None:
        """Stop the thread (a parse under way is left to end on its own)."""
        with self._lock:
            self._closed = True
            self._lock.notify()

    def _run(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._lock.wait()
                if self._closed or self._pending is None:
                    return
                raw, self._pending = self._pending, None
                self.busy = True
            try:
                parsed = parse_description(self._decode(raw))
            except Exception as err:  # noqa: BLE001 - not a std_msgs/String: refused
                parsed = Parsed(None, f'{_SOURCE} is not a std_msgs/String: {err}')
            with self._lock:
                self.busy = False
                if self._closed:
                    return
                if self._pending is not None:  # a newer one waits: this one is stale
                    self.superseded += 1
                    continue
                if self._result is not None:
                    self.superseded += 1
                self._result = parsed
            self._notify()


class LiveJointStates:
    """Joint states → poses, live (module docstring). ``rejected``: counts by cause not yet
    taken by :meth:`take_rejected`; ``description``: where the model came from."""

    def __init__(
        self,
        *,
        urdf_file: str = '',
        base_frame: str = '',
        body_frame: str = '',
        hold: int,
        description_limit: int = 0,
        decode: Callable[[bytes], str] | None = None,
        notify: Callable[[], None] = lambda: None,
    ) -> None:
        self.base_frame, self.body_frame, self.hold = base_frame, body_frame, hold
        self.description_limit = description_limit
        self._decode, self._notify = decode, notify
        self.parser: DescriptionParser | None = None  # made at the first description
        self._last_raw = b''
        self.descriptions = {'received': 0, 'too large': 0, 'unchanged': 0, 'used': 0}
        self.refusal = ''  # the last description refused unread, and why
        self.model: RobotModel | None = None
        self.poses: JointStatePoses | None = None
        self.sensor: str | None = None
        self.description = 'waiting for robot_description' if not urdf_file else urdf_file
        self.model_error = ''
        self.chain_error = ''
        self.joint_error = ''
        self.rejected: dict[str, int] = {}
        self._held: list[tuple[NDArray[np.int64], list[JointStateGroup]]] = []
        self._held_count = 0
        if urdf_file:
            try:
                self._use(load_urdf(urdf_file), urdf_file)
            except RobotError as err:
                self.model_error = str(err)

    # ------------------------------------------------------------------ state
    @property
    def error(self) -> str:
        """Why poses cannot be made now ('' = none)."""
        return self.model_error or self.chain_error or self.joint_error

    @property
    def ready(self) -> bool:
        return self.poses is not None

    @property
    def wrench(self) -> WrenchTransform | None:
        """``X_B_S``: the wrench moved from the sensor's frame into B (None: the same)."""
        return self.poses.wrench if self.poses is not None else None

    @property
    def body(self) -> str:
        """B: ``body_frame``, or the sensor's frame, or '' while neither is known."""
        return self.body_frame or self.sensor or ''

    def values(self) -> list[tuple[str, str]]:
        """Diagnostic values of this input."""
        p = self.poses
        return [
            ('pose source', 'joint_states'),
            ('robot description', self.description),
            ('base frame', p.chain.base if p else self.base_frame or '(URDF root)'),
            ('body frame', self.body or '(the wrench frame, none yet)'),
            ('sensor frame', self.sensor if self.sensor is not None else '(no wrench yet)'),
            ('chain joints', ', '.join(p.chain.actuated) if p else ''),
            ('joint states held', str(self._held_count)),
            *((f'robot descriptions {k}', str(n)) for k, n in self.descriptions.items()),
            ('robot descriptions superseded', str(self.parser.superseded if self.parser else 0)),
            ('robot description parsing', str(bool(self.parser and self.parser.working))),
            ('robot description refused', self.refusal or 'none'),
        ]

    # ------------------------------------------------------------------ inputs
    def set_description(self, text: str) -> str:
        """A new robot description (URDF text), parsed here; a line for the log."""
        return self._apply(parse_description(text))

    def receive_description(self, raw: bytes) -> str | None:
        """A serialized description from the network: refused unread when it is larger than
        ``description_limit`` (a line for the log), else parsed on the parser's thread (None;
        :meth:`take_parsed` gives the result)."""
        self.descriptions['received'] += 1
        if self.description_limit and len(raw) > self.description_limit:
            self.descriptions['too large'] += 1
            self.refusal = (
                f'{len(raw)} bytes, above max_description_size ({self.description_limit} bytes)'
            )
            return f'robot description refused: {self.refusal}'
        if raw == self._last_raw:
            self.descriptions['unchanged'] += 1
            return None
        self._last_raw = raw
        if self.parser is None:
            assert self._decode is not None, 'receive_description needs decode'
            self.parser = DescriptionParser(decode=self._decode, notify=self._notify)
        self.parser.submit(raw)
        return None

    def take_parsed(self) -> str | None:
        """Put a description the parser finished into use; a line for the log (None: none)."""
        parsed = self.parser.take() if self.parser is not None else None
        if parsed is None:
            return None
        self.descriptions['used'] += 1  # (a refusal by the parser too: it is the newest)
        return self._apply(parsed)

    def close(self) -> None:
        """Stop the parser's thread."""
        if self.parser is not None:
            self.parser.close()

    def _apply(self, parsed: Parsed) -> str:
        model = parsed.model
        if model is None:
            self.model_error = parsed.error
            return f'robot description refused: {parsed.error}'
        self.model_error = ''
        self._use(model, _SOURCE)
        joints = len(model.joints)
        return f'robot description {model.name!r}: {len(model.links)} links, {joints} joints'

    def set_sensor(self, frame_id: str) -> None:
        """The wrench's header.frame_id (the sensor's frame S), once known."""
        if self.sensor is None or frame_id != self.sensor:
            self.sensor = frame_id
            self._chain()

    def configure(self, *, base_frame: str, body_frame: str) -> None:
        """New frames (the sums are restarted by the caller)."""
        self.base_frame, self.body_frame = base_frame, body_frame
        self._chain()

    def _use(self, model: RobotModel, description: str) -> None:
        self.model, self.description = model, description
        self._chain()

    def _chain(self) -> None:
        self.poses = None
        self.chain_error = ''
        if self.model is None or self.sensor is None and not self.body_frame:
            return
        body = self.body
        if not body:
            self.chain_error = (
                'the wrench messages have no header.frame_id: set body_frame to the link of '
                'the body'
            )
            return
        try:
            self.poses = JointStatePoses(
                self.model,
                base=self.base_frame or self.model.root,
                body=body,
                sensor=self.sensor or None,
            )
        except RobotError as err:
            self.chain_error = str(err)

    def _count(self, cause: str, n: int) -> None:
        if n:
            self.rejected[cause] = self.rejected.get(cause, 0) + int(n)

    def take_rejected(self) -> dict[str, int]:
        """The rejections counted since the last call (emptied)."""
        out, self.rejected = self.rejected, {}
        return out

    def push(self, stamps: NDArray[np.int64], groups: Sequence[JointStateGroup]) -> PoseBatch:
        """The poses of B in W of these messages (and of those held), as far as possible."""
        if len(stamps):
            self._held.append((stamps, list(groups)))
            self._held_count += int(len(stamps))
        if self.poses is None:
            # held while the model or the sensor frame is awaited; with a model or a chain
            # that cannot be used, rejected at once
            limit = 0 if self.model_error or self.chain_error else self.hold
            cause = 'joint_state_no_chain' if self.chain_error else 'joint_state_no_robot_model'
            while self._held_count > limit and self._held:
                old, _ = self._held.pop(0)
                self._held_count -= int(len(old))
                self._count(cause, len(old))
            return _EMPTY
        parts = []
        for s, g in self._held:
            out = self.poses.convert(s, g)
            for cause, n in out.rejected.items():
                self._count(cause, n)
            if out.missing:
                self.joint_error = self.poses.describe_missing(out.missing[0][1])
            elif len(out.stamps):
                self.joint_error = ''
            parts.append(out)
        self._held, self._held_count = [], 0
        if not parts:
            return _EMPTY
        return PoseBatch(
            np.concatenate([p.stamps for p in parts]),
            np.concatenate([p.positions for p in parts]),
            np.concatenate([p.quaternions for p in parts]),
        )

    def drop_held(self) -> None:
        """Forget the held messages (a reset)."""
        self._held, self._held_count = [], 0
