"""Frames decoded ahead of use in a background thread, as a camera driver delivers them.

PNG inflation of a 1024x512 frame costs 15-20 ms, about as much as tracking it; OpenCV's
decoders release the GIL, so a loader thread overlaps decoding with the consumer's work on
another core. Frames still come out in order, and a frame that fails to load raises its
error (e.g. ``DataError``) when the consumer reaches it, not earlier.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Generic, TypeVar

T = TypeVar("T")


class Prefetcher(Generic[T]):
    """Iterates ``(index, load(index))`` over ``indices`` with up to ``depth`` frames loaded
    ahead. ``loader_cpu_sec``: CPU seconds the loader thread spent on the loads finished so
    far (to keep decoding out of a consumer's CPU-time measurements)."""

    def __init__(self, load: Callable[[int], T], indices: Iterable[int], depth: int = 4):
        if depth < 1:
            raise ValueError(f"prefetch depth must be >= 1, got {depth}")
        self._load, self._indices, self._depth = load, iter(indices), depth
        self.loader_cpu_sec = 0.0

    def _timed_load(self, index: int) -> T:
        c0 = time.thread_time()
        try:
            return self._load(index)
        finally:
            self.loader_cpu_sec += time.thread_time() - c0  # one writer: the loader thread

    def __iter__(self) -> Iterator[tuple[int, T]]:
        pool = ThreadPoolExecutor(1, thread_name_prefix="frame-loader")
        queue: deque[tuple[int, Future]] = deque()
        try:
            for index in self._indices:
                queue.append((index, pool.submit(self._timed_load, index)))
                if len(queue) > self._depth:
                    index, future = queue.popleft()
                    yield index, future.result()
            while queue:
                index, future = queue.popleft()
                yield index, future.result()
        finally:  # also when the consumer stops early: drop what was not started
            pool.shutdown(wait=True, cancel_futures=True)
