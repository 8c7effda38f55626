"""What a read of a damaged bag met: :class:`Salvage` (the report) and :class:`Tally`.

A leaf module (nothing of the package imported), so that :mod:`fayet_ros.bag.reader` offers
:class:`Salvage` without loading the readers of :mod:`fayet_ros.bag.salvage`, which only a
damaged bag needs. What the counts count: see :mod:`fayet_ros.bag.salvage`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ['Salvage', 'Tally']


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

    (A plain class, not a dataclass: one dataclass costs 0.3 ms of every start-up.)
    """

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
