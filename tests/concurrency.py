"""A helper for thread-safety tests: the same calls from several threads at once."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import numpy as np


def assert_threads_match_serial(call: Callable[..., np.ndarray], inputs: Sequence[tuple],
                                threads: int = 4, calls: int = 3) -> None:
    """Run ``call(*inputs[i])`` serially, then from ``threads`` threads at once (thread t
    makes ``calls`` calls, starting at input t), and assert every answer is identical."""
    serial = [call(*args) for args in inputs]
    got: dict[int, list[np.ndarray]] = {}
    n = len(inputs)

    def work(t: int) -> None:
        got[t] = [call(*inputs[(t + k) % n]) for k in range(calls)]

    pool = [threading.Thread(target=work, args=(t,)) for t in range(threads)]
    for th in pool:
        th.start()
    for th in pool:
        th.join()
    assert sorted(got) == list(range(threads)), "a worker thread raised"
    for t in range(threads):
        for k in range(calls):
            np.testing.assert_array_equal(got[t][k], serial[(t + k) % n])
