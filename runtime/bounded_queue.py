"""A queue from one producer thread to one consumer thread, bounded in items and in bytes.

The recorder, its live view and the Foxglove node hand messages from the bus's thread to a
worker of their own. None may block the bus, and none may let a slow worker take the host's
memory: an item that would pass either bound is refused (the caller drops and counts it). The
byte count is kept as two totals, each written by one thread only (added by :meth:`offer`,
taken by :meth:`take`), so the two threads share no lock.
"""

from __future__ import annotations

import collections
from typing import Any

from inhand.core.errors import UserError


class BoundedQueue:
    """At most ``max_items`` items and ``max_bytes`` bytes (as the producer counts them); an
    item larger than ``max_bytes`` is never queued. Negative bounds: UserError (one line)."""

    def __init__(self, max_items: int, max_bytes: int) -> None:
        if max_items < 0 or max_bytes < 0:
            raise UserError(f"queue bounds must be >= 0 (messages {max_items}, bytes {max_bytes})")
        self.max_items, self.max_bytes = int(max_items), int(max_bytes)
        self._items: collections.deque = collections.deque()   # (nbytes, item)
        self._bytes_in = 0    # producer thread only
        self._bytes_out = 0   # consumer thread only

    def __len__(self) -> int:
        return len(self._items)

    @property
    def nbytes(self) -> int:
        """Bytes queued now (read from either thread: a moment's value)."""
        return self._bytes_in - self._bytes_out

    def has_room(self, nbytes: int) -> bool:
        """Whether an item of ``nbytes`` bytes would be queued now (producer thread): ask
        first, and copy a record only when it will be kept."""
        return len(self._items) < self.max_items and self.nbytes + nbytes <= self.max_bytes

    def offer(self, item: Any, nbytes: int) -> bool:
        """Queue ``item`` of ``nbytes`` bytes (producer thread); False (not queued) when it
        would pass a bound."""
        if not self.has_room(nbytes):
            return False
        self._bytes_in += nbytes
        self._items.append((nbytes, item))
        return True

    def take(self) -> Any:
        """The oldest item (consumer thread); IndexError when empty."""
        nbytes, item = self._items.popleft()
        self._bytes_out += nbytes
        return item

    def clear(self) -> int:
        """Drop everything queued (consumer thread); the number of items dropped."""
        n = 0
        while self._items:
            self.take()
            n += 1
        return n
