"""Time at the ROS and bag boundary: header stamps are integer nanoseconds since the epoch
(``sec * NS + nanosec``), converted to seconds once, inside."""

from __future__ import annotations

__all__ = ['NS']

#: Nanoseconds per second.
NS = 1_000_000_000
