"""Gaps live (issue 17 item 6): fayet_node fed by fayet_play over DDS counts the messages
missing in the stamps of each stream and says so in its diagnostics, WARN above 1 %."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
import signal
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import pytest
from rclpy.qos import QoSProfile
from test_gaps import MISSING, holes_recording, write_holes
from test_node import REPO, new_namespace
from test_play import (
    Listener,
    NodeProcess,
    finish,
    play,
    reliable_inputs,
    sent_counts,
    wait_flushed_end,
)

from fayet_ros.ros.node import STATUS_NAME

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _statuses(listener: Listener, since: float = 0.0) -> list[DiagnosticStatus]:
    """The node's statuses that arrived after ``since`` (monotonic), oldest first."""
    return [
        s
        for arrival, msg in listener.got['diagnostics']
        if arrival > since
        for s in msg.status
        if s.name == STATUS_NAME
    ]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


@contextmanager
def _node(*parameters: str) -> Iterator[tuple[str, Listener]]:
    """fayet_node in a namespace of its own (idle flush after 1 s) and a listener of its
    diagnostics; stopped with SIGINT, cleanly."""
    ns = new_namespace()
    listener = Listener(ns, {'diagnostics': (DiagnosticArray, QoSProfile(depth=1000))})
    node = NodeProcess(ns, 'flush_after:=1.0', *(p.format(ns=ns) for p in parameters))
    try:
        listener.spin_until(
            lambda: bool(_statuses(listener)) or node.proc.poll() is not None,
            30.0,
            'fayet_node to come up',
        )
        assert node.proc.poll() is None, node.output()
        yield ns, listener
    finally:
        code = node.stop(signal.SIGINT, 'SIGINT')
        listener.close()
    assert code == 0 and 'Traceback' not in node.output(), node.output()


def _play(
    listener: Listener, bag_path: Path, ns: str, *args: str
) -> tuple[tuple[int, int], float]:
    """fayet_play of the bag into ns; (pose, wrench) messages sent and when it ended."""
    player = play(bag_path, ns, '--wait-timeout', '10', *args)
    listener.spin_until(lambda: player.poll() is not None, 120.0, 'fayet_play to end')
    _, err = finish(player, 5.0, 'fayet_play')
    assert player.returncode == 0, err
    return sent_counts(err), time.monotonic()


def _status_of(listener: Listener, values: dict[str, str]) -> DiagnosticStatus:
    return next(s for s in reversed(_statuses(listener)) if _values(s) == values)


def test_a_replay_with_holes_shows_them_in_the_diagnostics(tmp_path: Path) -> None:
    # a bag with holes (test_gaps.holes_recording: the wrenches of [5 s, 6 s) taken out,
    # 3 % of the poses dropped at random), played reliably into a node with reliable inputs:
    # every message sent arrives, and what is missing is what the bag lacks, exactly
    holes = holes_recording()
    bag_path = write_holes(holes, tmp_path / 'holes')
    pose, wrench = holes.expected('pose'), holes.expected('wrench')
    with _node(*reliable_inputs('{ns}')) as (ns, listener):
        sent, _ = _play(listener, bag_path, ns, '--rate', '3')
        values = wait_flushed_end(listener, sent)
        status = _status_of(listener, values)
    assert sent == (int(holes.keep_pose.sum()), int(holes.keep_wrench.sum()))
    assert values['rejected: wrench_gap'] == '1000' and values['wrench gaps'] == '1'
    assert values['wrench missing'] == '1000' and values['wrench missing (s)'] == '1.000'
    assert values['wrench missing (%)'] == '3.333'
    assert values['rejected: pose_gap'] == str(pose['missing'])
    assert values['pose gaps'] == str(pose['count'])
    assert values['pose missing (s)'] == f'{pose["seconds"]:.3f}'
    assert values['rejected: wrench_nonfinite'] == '2'  # rejected, not missing
    assert int(values['rejected']) == sum(
        int(v) for k, v in values.items() if k.startswith('rejected: ')
    )
    # WARN, saying what is missing: the wrench's 3.3 %; the poses' 0.1 % is not a problem
    assert status.level == DiagnosticStatus.WARN, status.message
    assert '1000 of 30000 wrench messages missing (3.3 %)' in status.message, status.message
    assert ' pose messages missing' not in status.message
    assert wrench['expected'] == 30000
    # the estimate is identified and fits (30 s of data): the gap is the only problem
    assert values['withheld'] == 'none' and values['fit'] == 'ok', status.message
    assert status.message.count(MISSING) == 1


def test_the_bundled_bag_replayed_has_no_gap_and_is_ok() -> None:
    bag_path = REPO / 'bags' / 'payload_noisy'
    with _node(*reliable_inputs('{ns}')) as (ns, listener):
        sent, _ = _play(listener, bag_path, ns, '--rate', '3')
        values = wait_flushed_end(listener, sent)
        status = _status_of(listener, values)
    assert sent == (6001, 30000)
    for stream in ('pose', 'wrench'):
        assert values[f'{stream} gaps'] == '0' and values[f'{stream} missing (s)'] == '0.000'
        assert f'rejected: {stream}_gap' not in values
    assert status.level == DiagnosticStatus.OK, status.message
    assert MISSING not in status.message


def test_a_replay_as_fast_as_possible_that_loses_messages_says_so() -> None:
    # the run: fayet_play --rate 0 into the node, best-effort inputs (the default)
    # with a short queue; what the node does not take in time is lost in bursts. The gaps
    # count what the stamps show: never more than was lost, and the status says it
    bag_path = REPO / 'bags' / 'payload_noisy'
    with _node('queue_depth:=100') as (ns, listener):
        sent, ended = _play(listener, bag_path, ns, '--rate', '0', '--qos', 'best_effort')

        def settled() -> bool:
            # the last three statuses (1 s apart when idle) agree: the idle flush is done
            last = [_values(s) for s in _statuses(listener, ended)[-3:]]
            return len(last) == 3 and last[0] == last[1] == last[2] and last[0]['flushes'] != '0'

        listener.spin_until(settled, 60.0, 'the node to take what it got and flush')
        status = _statuses(listener, ended)[-1]
    values = _values(status)
    received = (int(values['pose messages received']), int(values['wrench messages received']))
    lost = [s - r for s, r in zip(sent, received, strict=True)]
    if not any(lost):
        pytest.skip(f'nothing was lost at --rate 0 this time (sent {sent})')
    warned = []
    for stream, n_sent, n_got, n_lost in zip(
        ('pose', 'wrench'), sent, received, lost, strict=True
    ):
        missing = int(values[f'{stream} missing'])
        share = float(values[f'{stream} missing (%)']) / 100
        # never more than was lost; a stream that lost nothing has no gap
        assert missing <= n_lost, (stream, missing, n_lost)
        assert n_lost or missing == 0
        if n_lost > 0.05 * n_sent:  # lost in bursts: most of it in gaps
            assert missing >= 0.5 * n_lost, (stream, missing, n_lost)
        assert share == pytest.approx(missing / (n_got + missing), abs=1e-5)
        if share > 0.01:
            warned.append(stream)
            assert f' {stream} messages missing' in status.message, status.message
        else:
            assert f' {stream} messages missing' not in status.message, status.message
    if warned:
        assert status.level == DiagnosticStatus.WARN, status.message
