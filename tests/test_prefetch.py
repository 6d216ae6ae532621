"""``Prefetcher``: frames in order, errors at their frame, early stop, loader CPU time."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from i3dslam.errors import DataError
from i3dslam.prefetch import Prefetcher


def test_frames_come_in_order_loaded_off_the_main_thread():
    threads = set()

    def load(i):
        threads.add(threading.get_ident())
        return np.full(3, i) @ np.ones(3)  # a little CPU work

    prefetcher = Prefetcher(load, range(20), depth=3)
    got = list(prefetcher)
    assert [i for i, _ in got] == list(range(20))
    assert [v for _, v in got] == [3.0 * i for i in range(20)]
    assert threading.get_ident() not in threads
    assert prefetcher.loader_cpu_sec >= 0.0


def test_a_bad_frame_raises_when_reached():
    def load(i):
        if i == 5:
            raise DataError(f"frame {i}: unreadable")
        return i

    seen = []
    with pytest.raises(DataError, match="frame 5"):
        for i, _ in Prefetcher(load, range(10)):
            seen.append(i)
    assert seen == [0, 1, 2, 3, 4]


def test_stopping_early_does_not_load_everything():
    loaded = []
    for i, _ in Prefetcher(loaded.append, range(1000), depth=2):
        if i == 3:
            break
    assert len(loaded) <= 3 + 2 + 2
    with pytest.raises(ValueError, match="depth"):
        Prefetcher(lambda i: i, range(3), depth=0)
