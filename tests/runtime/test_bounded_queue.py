"""The bounded hand-off queue (runtime/bounded_queue.py): both bounds refuse, taking frees the
room again, and a producer and a consumer thread keep the byte count exact."""

from __future__ import annotations

import threading

import pytest

from inhand.core.errors import UserError
from inhand.runtime.bounded_queue import BoundedQueue


def test_the_item_bound_and_the_byte_bound_each_refuse() -> None:
    by_items = BoundedQueue(max_items=2, max_bytes=1000)
    assert by_items.offer("a", 1) and by_items.offer("b", 1)
    assert not by_items.offer("c", 1)
    by_bytes = BoundedQueue(max_items=100, max_bytes=10)
    assert by_bytes.offer("a", 6)
    assert not by_bytes.offer("b", 5)          # 11 bytes would pass the bound
    assert by_bytes.offer("c", 4)              # 10 do not
    assert len(by_bytes) == 2 and by_bytes.nbytes == 10


def test_taking_frees_room_in_order_and_clear_counts_what_it_dropped() -> None:
    q = BoundedQueue(max_items=10, max_bytes=10)
    q.offer("a", 6)
    assert not q.offer("b", 6)
    assert q.take() == "a" and q.nbytes == 0
    assert q.offer("b", 6) and q.offer("c", 4)
    assert q.clear() == 2 and len(q) == 0 and q.nbytes == 0
    with pytest.raises(IndexError):
        q.take()


def test_has_room_answers_as_offer_would() -> None:
    q = BoundedQueue(max_items=2, max_bytes=10)
    assert q.has_room(10) and not q.has_room(11)
    q.offer("a", 4)
    assert q.has_room(6) and not q.has_room(7)
    q.offer("b", 1)
    assert not q.has_room(0)                    # the item bound


def test_a_negative_bound_is_a_one_line_error() -> None:
    with pytest.raises(UserError, match=r"^queue bounds must be >= 0 \(messages 10, bytes -1\)$"):
        BoundedQueue(10, -1)


def test_one_producer_and_one_consumer_thread_keep_the_count_exact() -> None:
    q = BoundedQueue(max_items=64, max_bytes=1 << 20)
    n, taken, offered = 20_000, [], 0
    done = threading.Event()

    def consume() -> None:
        while not (done.is_set() and len(q) == 0):
            try:
                taken.append(q.take())
            except IndexError:
                pass

    worker = threading.Thread(target=consume)
    worker.start()
    for k in range(n):
        while not q.offer(k, 1 + k % 7):
            pass
        offered += 1
    done.set()
    worker.join(timeout=30)
    assert not worker.is_alive()
    assert taken == list(range(n)) and offered == n
    assert q.nbytes == 0
