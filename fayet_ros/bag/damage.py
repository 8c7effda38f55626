"""What a read of a bag met: :class:`Read` (the paths it took, the messages it delivered and
left out), and for a damaged bag :class:`Tally` (the running count) and :class:`Salvage`
(the report). Apart from the salvage readers, which only a damaged bag loads; what the
counts count: :mod:`fayet_ros.bag.salvage`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ['Read', 'Salvage', 'Tally']


@dataclass(frozen=True)
class Salvage:
    """What a read of a damaged bag met: ``reason`` (what was wrong, in words), ``messages``
    (messages read and delivered), ``bytes_skipped`` and ``chunks_lost`` (see
    :mod:`fayet_ros.bag.salvage` for what they count)."""

    reason: str
    messages: int
    bytes_skipped: int
    chunks_lost: int

    def warning(self) -> str:
        """What a front end says of it, on one line after ``warning: ``."""
        return (
            f'bag damaged ({self.reason}): read {self.messages} messages, skipped '
            f'{self.bytes_skipped} bytes, {self.chunks_lost} chunks lost'
        )


class Tally:
    """The running count of one read of a damaged bag; :meth:`freeze` gives the Salvage.
    (A plain class: every start-up imports it, and a dataclass is slow to create.)"""

    def __init__(self, reasons: list[str] | None = None) -> None:
        self.reasons: list[str] = list(reasons or [])
        self.messages = 0
        self.bytes_skipped = 0
        self.chunks_lost = 0

    def copy(self) -> Tally:
        twin = Tally(self.reasons)
        twin.messages, twin.bytes_skipped = self.messages, self.bytes_skipped
        twin.chunks_lost = self.chunks_lost
        return twin

    def note(self, reason: str) -> None:
        if reason not in self.reasons:
            self.reasons.append(reason)

    def freeze(self) -> Salvage:
        shown = self.reasons[:3]
        if len(self.reasons) > 3:
            shown.append(f'and {len(self.reasons) - 3} more problems')
        return Salvage('; '.join(shown), self.messages, self.bytes_skipped, self.chunks_lost)


class Read:
    """One read of a bag: the paths it took ('sqlite', 'indexed', 'rosbags', 'salvage'), the
    messages it delivered, those left out because they do not decode as their type, and once
    damage was met, the tally of the salvage."""

    def __init__(self) -> None:
        self.paths: list[str] = []
        self.tally: Tally | None = None
        self.delivered = 0  # messages delivered by every path of this read
        self.undecodable = 0  # messages left out because they do not decode as their type
        self.why_undecodable = ''

    def damaged(self, reason: str) -> Tally:
        if self.tally is None:
            self.tally = Tally()
        self.tally.note(reason)
        return self.tally

    def left_out(self, n: int, why: str) -> None:
        if self.tally is None:
            self.tally = Tally()
        self.undecodable += n
        self.delivered -= n
        self.why_undecodable = self.why_undecodable or why

    @property
    def salvaged(self) -> Salvage | None:
        if self.tally is None:
            return None
        tally = self.tally
        if self.undecodable:
            tally = tally.copy()
            tally.note(f'{self.undecodable} messages that do not decode were left out')
        return replace(tally.freeze(), messages=self.delivered)
