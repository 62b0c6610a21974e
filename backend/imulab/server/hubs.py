"""Bounded, thread-safe fan-out from the acquisition thread to any number of slow readers.

The producer appends to a ring buffer and never waits; each reader keeps its own cursor
and takes what is new when it is ready. A reader that falls more than the buffer behind
loses the oldest items and is told how many.
"""

from __future__ import annotations

import threading
from collections import deque
from itertools import islice
from typing import Generic, TypeVar

T = TypeVar("T")


class Hub(Generic[T]):
    """A ring buffer of the last `capacity` items, each with a sequence number."""

    def __init__(self, capacity: int) -> None:
        self._items: deque[T] = deque(maxlen=capacity)
        self._next_seq = 0
        self._lock = threading.Lock()

    def publish(self, item: T) -> None:
        with self._lock:
            self._items.append(item)
            self._next_seq += 1

    @property
    def seq(self) -> int:
        """Sequence number the next item will get (a new reader's starting cursor)."""
        with self._lock:
            return self._next_seq

    def since(self, cursor: int) -> tuple[int, list[T], int]:
        """(new cursor, items published at or after `cursor`, how many were lost)."""
        with self._lock:
            oldest = self._next_seq - len(self._items)
            lost = max(0, oldest - cursor)
            wanted = self._next_seq - max(cursor, oldest)
            # From the right: a deque is walked from an end, and new items are at the right.
            items = list(islice(reversed(self._items), wanted))
            items.reverse()
            return self._next_seq, items, lost
