"""``fayet_play``: publish a rosbag2's messages live, paced by their log time.

The replacement for ``ros2 bag play`` on a machine with rclpy from pip and no ros2 CLI.
The recorded bytes of each message are published unchanged, so header stamps (and every
other field) are exactly as recorded.

Words used here:

- log time: when the recorder received a message (the bag's own timestamp) [ns]
- rate: playback speed; 2 plays twice as fast as recorded; 0 or ``inf``: as fast as possible
- latched topic: ground truth (``geometry_msgs/msg/InertiaStamped``), ``/tf_static`` and
  ``/robot_description`` (the URDF, std_msgs/String, as robot_state_publisher offers it);
  published reliable and transient-local, so a subscriber that joins late still gets it
- stream topic: every other played topic, published with the ``--qos`` reliability
- clock: with ``--clock``, ``/clock`` (rosgraph_msgs/Clock) carries the playback position
  in log time, so that nodes with ``use_sim_time`` follow the bag

Pacing is by deadline: a message is due at ``start + (log time - first log time) / rate``
on ``time.perf_counter``; the player sleeps only when the next message is more than a
millisecond ahead, so messages due within that millisecond go out as one batch. As fast
as possible outruns a best-effort subscriber such as fayet_node: give a finite rate when
every message counts.
"""

from __future__ import annotations

import argparse
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
import importlib
import math
import os
from pathlib import Path
import signal
import sys
import time
from types import FrameType
from typing import Any, TextIO

from builtin_interfaces.msg import Time
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from fayet_ros.bag.damage import Salvage
from fayet_ros.bag.errors import BagError
from fayet_ros.bag.messages import INERTIA_TYPE
from fayet_ros.bag.reader import iter_raw, list_topics, time_range
from fayet_ros.core.stamps import NS

__all__ = ['BagSource', 'PlaySettings', 'Player', 'main']

_AHEAD = 0.001  # s: sleep only when the next message is due later than this
_SLICE = 0.05  # s: longest single sleep (progress and clock keep running in long gaps)
_DEPTH = 1000  # history depth of the stream publishers
# s after the subscribers are matched, for their side of the match: a best-effort reader
# that has not yet matched the writer drops what it is sent
_SETTLE = 0.5
# s to stay alive after the last message: best-effort readers do not acknowledge, and
# messages still in transit when the process ends are lost
_LINGER = 0.5
_LATCHED_TYPES = (INERTIA_TYPE,)
_LATCHED_TOPICS = ('/tf_static', '/robot_description')


def _message_class(msgtype: str) -> type | None:
    """The rclpy message class of ``pkg/msg/Name``, None if it is not installed."""
    package, _, name = msgtype.split('/') if msgtype.count('/') == 2 else ('', '', '')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError, ValueError):
        return None


@dataclass(frozen=True)
class PlayedTopic:
    """One topic to publish: name, message type, message class, latched or not, count."""

    name: str
    msgtype: str
    msg_class: type
    latched: bool
    count: int


class BagSource:
    """The raw messages of some topics of a rosbag2 directory, in log-time order.

    Memory is bounded: messages are read as the reader streams them.
    ``topics``: names to play (default: every topic whose message type is installed);
    ``start``: seconds from the start of the bag to skip; ``duration``: seconds to play from
    there (default: to the end).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        topics: list[str] | None = None,
        start: float = 0.0,
        duration: float = math.inf,
    ) -> None:
        self.path = Path(os.fspath(path))
        infos = list_topics(self.path)  # BagError for anything that is not a readable bag
        by_name = {t.name: t for t in infos}
        if topics:
            missing = [t for t in topics if t not in by_name]
            if missing:
                have = ', '.join(sorted(by_name)) or 'none'
                raise BagError(f'no topic {", ".join(missing)} in the bag; topics: {have}')
            names = list(dict.fromkeys(topics))
        else:
            names = [t.name for t in infos]
        self.topics: list[PlayedTopic] = []
        self.skipped: list[str] = []
        for name in names:
            info = by_name[name]
            cls = _message_class(info.msgtype)
            if cls is None:
                if topics:
                    raise BagError(f'topic {name}: message type {info.msgtype} is not installed')
                self.skipped.append(f'{name} ({info.msgtype})')
                continue
            latched = info.msgtype in _LATCHED_TYPES or name in _LATCHED_TOPICS
            self.topics.append(PlayedTopic(name, info.msgtype, cls, latched, info.count))
        if not self.topics:
            raise BagError(f'nothing to play in {str(self.path)!r}: no topic of a known type')
        if not (start >= 0 and math.isfinite(start)):
            raise BagError(f'expected --start >= 0 s, got {start}')
        if not duration > 0:
            raise BagError(f'expected --duration > 0 s, got {duration}')
        self.start_ns, end = time_range(self.path)
        self.end_ns = end - 1  # the last message's log time
        self.first_ns = self.start_ns + int(round(start * NS))
        # stop: first log time not played
        self.stop_ns = (
            self.end_ns + 1
            if duration == math.inf
            else min(self.first_ns + int(round(duration * NS)), self.end_ns + 1)
        )

    @property
    def message_count(self) -> int:
        """Messages of the played topics in the whole bag (ignoring ``start``)."""
        return sum(t.count for t in self.topics)

    def messages(self) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time [ns], serialized message) from ``start`` on."""
        return iter_raw(
            self.path,
            topics=[t.name for t in self.topics],
            start=self.first_ns,
            stop=self.stop_ns,
        )


@dataclass(frozen=True)
class PlaySettings:
    """How to play: ``rate`` (0 or inf: as fast as possible), ``loop``, ``reliable`` stream
    QoS (else best effort), ``clock`` rate [Hz] of /clock (0: none), ``wait_subscribers``
    per stream topic before starting, at most ``wait_timeout`` [s], ``progress``
    ('tty', 'lines' or 'none')."""

    rate: float = 1.0
    loop: bool = False
    reliable: bool = True
    clock: float = 0.0
    wait_subscribers: int = 1
    wait_timeout: float = 5.0
    progress: str = 'none'

    def __post_init__(self) -> None:
        if not self.rate >= 0:
            raise ValueError(
                f'Expected rate >= 0 (0 or inf: as fast as possible), got {self.rate}.'
            )
        if not (self.clock >= 0 and math.isfinite(self.clock)):
            raise ValueError(f'Expected a clock rate >= 0 Hz, got {self.clock}.')
        if self.wait_subscribers < 0 or not self.wait_timeout >= 0:
            raise ValueError(
                'Expected wait_subscribers >= 0 and wait_timeout >= 0 s, got '
                f'{self.wait_subscribers}, {self.wait_timeout}.'
            )
        if self.progress not in ('tty', 'lines', 'none'):
            raise ValueError(f"Expected progress 'tty', 'lines' or 'none', got {self.progress!r}.")


class Player:
    """Publishes a :class:`BagSource` on a node; ``sent`` counts messages per topic."""

    def __init__(
        self, node: Node, source: BagSource, settings: PlaySettings, *, out: TextIO = sys.stderr
    ) -> None:
        self.node = node
        self.source = source
        self.settings = settings
        self.out = out
        self.sent: Counter = Counter()
        self.damage: Salvage | None = None  # what a read of a damaged bag met
        stream_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE
            if settings.reliable
            else ReliabilityPolicy.BEST_EFFORT,
        )
        latched_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.publishers = {
            t.name: node.create_publisher(
                t.msg_class, t.name, latched_qos if t.latched else stream_qos
            )
            for t in source.topics
        }
        self._clock = node.create_publisher(Clock, '/clock', 10) if settings.clock > 0 else None
        self._clock_due = 0.0
        self._progress_due = 0.0
        self._position_ns = source.first_ns
        self._started = time.perf_counter()

    # ------------------------------------------------------------------ start
    def wait_for_subscribers(self) -> bool:
        """Wait (bounded) until each stream topic has enough subscribers; True if so."""
        need = self.settings.wait_subscribers
        streams = [self.publishers[t.name] for t in self.source.topics if not t.latched]
        if need == 0 or not streams:
            return True
        deadline = time.monotonic() + self.settings.wait_timeout
        while True:
            short = [p for p in streams if p.get_subscription_count() < need]
            if not short:
                time.sleep(_SETTLE)
                return True
            if time.monotonic() >= deadline:
                if self.settings.progress != 'none':
                    names = ', '.join(p.topic_name for p in short)
                    self.out.write(
                        f'fayet_play: fewer than {need} subscriber(s) on {names} after '
                        f'{self.settings.wait_timeout:g} s; playing anyway\n'
                    )
                return False
            time.sleep(0.02)

    # ------------------------------------------------------------------ playing
    def run(self) -> None:
        """Play the bag (again and again with ``loop``)."""
        self._started = time.perf_counter()
        while True:
            self._play_once()
            if not self.settings.loop:
                break
        self._end_progress()

    def _play_once(self) -> None:
        rate = self.settings.rate
        paced = 0 < rate < math.inf
        publishers = self.publishers
        sent = self.sent
        first_ns: int | None = None
        t0 = time.perf_counter()
        now = t0
        messages = self.source.messages()
        for topic, log_ns, raw in messages:
            if first_ns is None:
                first_ns, t0 = log_ns, time.perf_counter()
                self._publish_clock(log_ns)
            if paced:
                due = t0 + (log_ns - first_ns) / (NS * rate)
                now = time.perf_counter()
                if due - now > _AHEAD:
                    self._wait_until(due, first_ns, t0, log_ns)
                    now = time.perf_counter()
            else:
                now = time.perf_counter()
            publishers[topic].publish(raw)
            sent[topic] += 1
            self._position_ns = log_ns
            if now >= self._clock_due:
                self._publish_clock(log_ns)
            if now >= self._progress_due:
                self._show_progress(now)
        salvaged = getattr(messages, 'salvaged', None)
        if salvaged is not None and self.damage is None:
            self.damage = salvaged
            print(f'warning: {salvaged.warning()}', file=sys.stderr)

    def _wait_until(self, due: float, first_ns: int, t0: float, next_ns: int) -> None:
        """Sleep until due; /clock and progress go on (in log time) meanwhile."""
        while True:
            now = time.perf_counter()
            left = due - now
            if left <= 0:
                return
            if now >= self._clock_due:
                position = first_ns + int((now - t0) * self.settings.rate * NS)
                self._publish_clock(min(max(position, self._position_ns), next_ns))
            if now >= self._progress_due:
                self._show_progress(now)
            time.sleep(max(min(left, _SLICE, self._clock_due - now), 0.0))

    def _publish_clock(self, log_ns: int) -> None:
        if self._clock is None:
            self._clock_due = math.inf
            return
        sec, nsec = divmod(int(log_ns), NS)
        self._clock.publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
        self._clock_due = time.perf_counter() + 1.0 / self.settings.clock

    # ------------------------------------------------------------------ progress
    def _progress_line(self, now: float) -> str:
        src = self.source
        done = (self._position_ns - src.start_ns) / NS
        total = (min(src.stop_ns, src.end_ns) - src.start_ns) / NS
        share = 100.0 * done / total if total > 0 else 100.0
        speed = 'max' if not 0 < self.settings.rate < math.inf else f'{self.settings.rate:g}'
        return (
            f'fayet_play: {done:7.2f} / {total:.2f} s ({share:5.1f} %), '
            f'{sum(self.sent.values())} messages, rate x{speed}, {now - self._started:.1f} s'
        )

    def _show_progress(self, now: float) -> None:
        mode = self.settings.progress
        if mode == 'tty':
            self.out.write('\r' + self._progress_line(now))
            self.out.flush()
            self._progress_due = now + 0.1
        elif mode == 'lines':
            if now - self._started > 0.5:  # not at the very start
                self.out.write(self._progress_line(now) + '\n')
                self.out.flush()
            self._progress_due = now + 5.0
        else:
            self._progress_due = math.inf

    def _end_progress(self) -> None:
        if self.settings.progress == 'tty':
            self.out.write('\r' + self._progress_line(time.perf_counter()) + '\n')

    def summary(self) -> str:
        """One line: messages published per topic and the wall time it took."""
        per_topic = ', '.join(f'{t.name} {self.sent[t.name]}' for t in self.source.topics)
        return (
            f'fayet_play: published {sum(self.sent.values())} messages in '
            f'{time.perf_counter() - self._started:.2f} s ({per_topic})'
        )

    def finish(self, timeout: float = 10.0) -> list[str]:
        """Wait (bounded) until reliable subscribers have acknowledged every message, and
        a moment more for best-effort ones. The topics whose messages some subscriber had
        not acknowledged by then: those messages may be lost when the process ends (a
        subscriber that stalls, or a machine so loaded that delivery trails)."""
        deadline = time.monotonic() + timeout
        pending = []
        for pub in self.publishers.values():
            left = max(deadline - time.monotonic(), 0.0)
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                pending.append(pub.topic_name)
        time.sleep(_LINGER)
        return pending


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog='fayet_play',
        description="Publish a rosbag2's messages live with their recorded header stamps, "
        'paced by the log time (a pip-only replacement for ros2 bag play). ROS arguments '
        'may follow --ros-args (e.g. -r /pose:=/robot/pose).',
    )
    p.add_argument('bag', help='rosbag2 directory (mcap or sqlite3)')
    p.add_argument(
        '--rate',
        type=float,
        default=1.0,
        metavar='R',
        help='playback speed, 1 = as recorded (default); 0 or inf = as fast as possible',
    )
    p.add_argument('--loop', action='store_true', help='play again and again (Ctrl-C stops)')
    p.add_argument(
        '--start', type=float, default=0.0, metavar='S', help='skip the first S seconds'
    )
    p.add_argument(
        '--duration',
        type=float,
        default=math.inf,
        metavar='S',
        help='play S seconds of the bag (from --start; default: to the end)',
    )
    p.add_argument(
        '--topics', nargs='+', metavar='TOPIC', help='topics to play (default: all known types)'
    )
    p.add_argument(
        '--qos',
        choices=('reliable', 'best_effort'),
        default='reliable',
        help='reliability of the stream topics (default reliable; latched topics are always '
        'reliable and transient-local)',
    )
    p.add_argument(
        '--clock',
        type=float,
        nargs='?',
        const=100.0,
        default=0.0,
        metavar='HZ',
        help='publish /clock from the log time at HZ (default 100 when given)',
    )
    p.add_argument(
        '--wait-subscribers',
        type=int,
        default=1,
        metavar='N',
        help='before starting, wait until each stream topic has N subscribers (default 1; '
        '0 = do not wait), at most --wait-timeout seconds',
    )
    p.add_argument(
        '--wait-timeout',
        type=float,
        default=5.0,
        metavar='S',
        help='longest wait for subscribers in seconds (default 5)',
    )
    p.add_argument('--quiet', action='store_true', help='no progress and no summary')
    return p


class _Stop(Exception):
    """SIGINT or SIGTERM: stop playing."""


def _on_signal(signum: int, frame: FrameType | None) -> None:
    raise _Stop()


def main(args: list[str] | None = None) -> int:
    """Console entry ``fayet_play``; exit status 0 at the end, 1 with ``error: ...``.

    ``args``: the command-line arguments after the program name (default ``sys.argv[1:]``).
    """
    argv = ['fayet_play', *(sys.argv[1:] if args is None else args)]
    ns = _parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    if ns.quiet:
        progress = 'none'
    else:
        progress = 'tty' if sys.stderr.isatty() else 'lines'
    try:
        settings = PlaySettings(
            rate=ns.rate,
            loop=ns.loop,
            reliable=ns.qos == 'reliable',
            clock=ns.clock,
            wait_subscribers=ns.wait_subscribers,
            wait_timeout=ns.wait_timeout,
            progress=progress,
        )
        source = BagSource(ns.bag, topics=ns.topics, start=ns.start, duration=ns.duration)
    except (BagError, ValueError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    if source.skipped and not ns.quiet:
        print(
            f'fayet_play: not played (type not installed): {", ".join(source.skipped)}',
            file=sys.stderr,
        )
    # both taken here: a process started in the background inherits SIGINT ignored
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node: Any = None
    player: Player | None = None
    status = 0
    try:
        node = rclpy.create_node('fayet_play')
        player = Player(node, source, settings)
        player.wait_for_subscribers()
        player.run()
        pending = player.finish()
        if pending:
            print(
                f'warning: not every message acknowledged by every subscriber within 10 s '
                f'({", ".join(pending)}); some may not have arrived',
                file=sys.stderr,
            )
    except (KeyboardInterrupt, _Stop):
        if player is not None and not ns.quiet:
            player._end_progress()
            print('fayet_play: interrupted', file=sys.stderr)
    except BagError as err:
        print(f'\nerror: {err}', file=sys.stderr)
        status = 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if player is not None and not ns.quiet and status == 0:
            print(player.summary(), file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
