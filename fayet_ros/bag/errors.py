"""The bag layer's one exception type, :class:`BagError`, and what a bag's topics are
(:class:`TopicInfo`): no rosbags, imported by every module of the layer."""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path

from fayet_ros.errors import one_line

__all__ = ['BagError', 'TopicInfo', 'as_path', 'read_failed']


class BagError(Exception):
    """A bag cannot be read or written as asked (the one exception type of this layer)."""


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, message type and message count."""

    name: str
    msgtype: str
    count: int


def as_path(path: str | os.PathLike[str]) -> Path:
    """A bag path given as str or os.PathLike, else a BagError."""
    try:
        return Path(os.fspath(path))
    except TypeError:
        raise BagError(f'expected a bag path (str or os.PathLike), got {path!r}') from None


def read_failed(bag: Path, err: BaseException | str) -> BagError:
    """The error of a bag that cannot be read, with what was met (one line)."""
    text = err if isinstance(err, str) else one_line(err)
    return BagError(f'cannot read bag {str(bag)!r} (damaged or truncated?): {text}')
