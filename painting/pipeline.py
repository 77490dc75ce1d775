"""Bounded background threads for the painting job: read sample k+1 and write sample k-1 while k is painted.

Reading (``np.fromfile``, file reads, ``cv2.imdecode``, numpy's float64 matmuls) and writing (``np.save`` into
a buffer, sha256, write + fsync) spend most of their time outside the GIL, so one reader and one writer
thread overlap with the segmenter and the paint kernels in the main thread. Both queues are bounded
(``depth`` items waiting, default 1), so at most ``depth + 1`` samples are read ahead and ``depth + 1``
painted samples wait to be written.

Failure semantics (both must never hang):
- ``Prefetcher``: an exception raised while producing item k is re-raised, unchanged (its type, message and
  traceback: a ``DataError`` names its file), by the consumer when it asks for item k; items before k are
  delivered first. Closing it early (the consumer failed, or stopped) stops the thread.
- ``BackgroundWriter``: an exception raised by the consume function stops the writer; the next ``put`` (or
  ``close``) re-raises it in the caller. ``close`` writes everything already put, in order, then joins.
"""
from __future__ import annotations

import queue
import threading
from typing import Callable, Generic, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")

_POLL_S = 0.05   # how often a blocked put/get looks whether the other side has stopped
_DONE = object()


class _Failure:
    __slots__ = ("exc",)

    def __init__(self, exc: BaseException):
        self.exc = exc


class Prefetcher(Generic[T, R]):
    """``for key, value in Prefetcher(load, keys)``: ``load(key)`` runs in a background thread, in order, at most
    ``depth`` results ahead of the consumer. Use it as a context manager (or call ``close``)."""

    def __init__(self, load: Callable[[T], R], keys: Iterable[T], depth: int = 1, name: str = "paint-reader"):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._load = load
        self._keys = list(keys)
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        for key in self._keys:
            if self._stop.is_set():
                return
            try:
                value = self._load(key)
            except BaseException as e:   # handed to the consumer, which re-raises it
                self._put(_Failure(e))
                return
            if not self._put((key, value)):
                return
        self._put(_DONE)

    def __iter__(self) -> Iterator[tuple[T, R]]:
        while True:
            try:
                item = self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                if not self._thread.is_alive() and self._queue.empty():
                    raise RuntimeError("the reader thread ended without a result") from None
                continue
            if item is _DONE:
                return
            if isinstance(item, _Failure):
                self.close()
                raise item.exc
            yield item

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join()

    def __enter__(self) -> "Prefetcher[T, R]":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BackgroundWriter(Generic[T]):
    """``put(item)`` hands an item to ``consume`` in a background thread, in order; at most ``depth`` items wait.
    ``close()`` (or leaving the ``with`` block) consumes every item already put, then re-raises the writer's
    exception if it had one."""

    def __init__(self, consume: Callable[[T], None], depth: int = 1, name: str = "paint-writer"):
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._consume = consume
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _DONE:
                return
            try:
                self._consume(item)
            except BaseException as e:
                self._error = e
                return

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            self._closed = True
            raise err

    def put(self, item: T) -> None:
        if self._closed:
            raise RuntimeError("put on a closed writer")
        while True:
            self._raise_if_failed()
            if not self._thread.is_alive():
                raise RuntimeError("the writer thread ended without an error")
            try:
                self._queue.put(item, timeout=_POLL_S)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        while self._thread.is_alive():
            try:
                self._queue.put(_DONE, timeout=_POLL_S)
                break
            except queue.Full:
                continue
        self._thread.join()
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def __enter__(self) -> "BackgroundWriter[T]":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
            return
        try:   # the caller failed: still write what it handed over; its own error is the one raised
            self.close()
        except BaseException:
            pass
