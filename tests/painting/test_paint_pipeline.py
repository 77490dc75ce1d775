"""painting.pipeline: bounded read-ahead and write-behind threads, in order, errors raised (never a hang)."""
from __future__ import annotations

import threading
import time

import pytest

from painting.pipeline import BackgroundWriter, Prefetcher
from scenes.errors import DataError


def test_prefetcher_keeps_order_and_reads_at_most_depth_plus_one_ahead():
    lock = threading.Lock()
    state = {"loaded": 0, "consumed": 0, "ahead": 0}

    def load(k):
        with lock:
            state["loaded"] += 1
            state["ahead"] = max(state["ahead"], state["loaded"] - state["consumed"])
        return k * k

    got = []
    with Prefetcher(load, range(20), depth=1) as it:
        for k, v in it:
            time.sleep(0.005)                 # a slow consumer: the reader waits on the queue
            got.append((k, v))
            with lock:
                state["consumed"] += 1
    assert got == [(k, k * k) for k in range(20)]
    assert state["ahead"] <= 3                # one in the queue, one loaded and waiting, one in the consumer


def test_prefetcher_raises_the_loaders_error_after_the_items_before_it():
    def load(k):
        if k == 3:
            raise DataError("/data/sweeps/x.pcd.bin", "points", "truncated")
        return k

    got = []
    with pytest.raises(DataError, match=r"x\.pcd\.bin"):
        with Prefetcher(load, range(10)) as it:
            for k, _ in it:
                got.append(k)
    assert got == [0, 1, 2]


def test_prefetcher_stops_when_the_consumer_leaves_early():
    loaded = []
    p = Prefetcher(lambda k: loaded.append(k) or k, range(1000), depth=1)
    with p as it:
        for k, _ in it:
            if k == 2:
                break
    assert not p._thread.is_alive() and len(loaded) <= 6


def test_writer_consumes_in_order_and_close_drains():
    out = []
    with BackgroundWriter(lambda x: (time.sleep(0.002), out.append(x))) as w:
        for i in range(15):
            w.put(i)
    assert out == list(range(15))


def test_writer_error_is_raised_by_a_later_put_or_by_close():
    def consume(x):
        if x == 2:
            raise OSError("disk full")

    w = BackgroundWriter(consume)
    with pytest.raises(OSError, match="disk full"):
        for i in range(100):
            w.put(i)
            time.sleep(0.01)
    w.close()                                  # already raised: closing again is quiet
    w2 = BackgroundWriter(consume)
    for i in range(3):
        w2.put(i)
    with pytest.raises(OSError, match="disk full"):
        w2.close()


def test_writer_still_writes_what_it_got_when_the_caller_fails():
    out = []
    with pytest.raises(KeyError):
        with BackgroundWriter(lambda x: (time.sleep(0.01), out.append(x))) as w:
            w.put(0)
            w.put(1)
            raise KeyError("painting failed")
    assert out == [0, 1]
