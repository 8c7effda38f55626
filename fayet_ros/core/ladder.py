"""The uncertainty's block scores at several block lengths, longest first (the ladder of
:class:`~fayet_ros.core.estimator.Estimator`): the covariance rests on the longest length that
has enough blocks, so the shorter ones go once a longer one has them.

Numpy only: part of the ROS-free core.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from fayet_ros.core.sums import FayetSums
from fayet_ros.core.uncertainty import ScoreSums

__all__ = ['Blocks', 'accumulate', 'in_use', 'prune']


@dataclass
class Blocks:
    """The uncertainty's block scores at one block length, and the block being filled."""

    length: float
    scores: ScoreSums
    current: FayetSums = field(default_factory=FayetSums)

    def scaled(self, f: float) -> None:
        self.scores = self.scores.scaled(f)
        self.current = self.current.scaled(f)


def prune(ladder: list[Blocks], needed: int) -> Blocks:
    """Once a block length has ``needed`` blocks, the shorter ones are never used again (the
    longest with enough is): stop keeping them. The shortest level left."""
    for i, level in enumerate(ladder[:-1]):
        if level.scores.blocks >= needed:
            del ladder[i + 1 :]
            break
    return ladder[-1]


def in_use(ladder: list[Blocks], needed: int) -> ScoreSums:
    """The scores of the longest block length that has ``needed`` blocks (else of the
    shortest)."""
    for level in ladder:
        if level.scores.blocks >= needed:
            return level.scores
    return ladder[-1].scores


def accumulate(into: FayetSums, piece: FayetSums) -> FayetSums:
    """``into`` becomes the sums of both, and is returned (in place: the same numbers as
    :meth:`FayetSums.merge`, without new arrays for every piece of every block length)."""
    for name in _ARRAYS:
        getattr(into, name).__iadd__(getattr(piece, name))
    for name in _NUMBERS:
        setattr(into, name, getattr(into, name) + getattr(piece, name))
    return into


_ARRAYS = tuple(f.name for f in fields(FayetSums) if f.type == 'NDArray[np.float64]')
_NUMBERS = tuple(f.name for f in fields(FayetSums) if f.type in ('float', 'int'))
