"""Compiled kernels over many rows split across the machine's cores.

The batched checks (``grid_verdicts``, ``cube_tests``, ``self_pairs``, ``aperture``) are numba kernels that
release the GIL (``nogil=True``) and treat their rows independently, so a large batch is cut into contiguous
parts, a few per core, taken in turn by the calling thread and a process-wide pool's threads, and the parts'
outputs are joined in order. The answers are those of one call over all rows (each row's arithmetic is the
same). The pool is made per process on first use (after a fork the parent's pool threads do not exist), its
size is the cores less one (the caller is the other), at most ``MAX_THREADS``; ``STAIRGRASP_KERNEL_THREADS``
sets the count (1: no split). Why threads rather than numba's ``parallel=True``: numba's default threading
layer (workqueue) must not be entered from two threads at once, and a service runs several workers.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

__all__ = ["MAX_THREADS", "MIN_ROWS", "PARTS_PER_THREAD", "in_background", "kernel_threads", "split_rows"]

MAX_THREADS = 4
MIN_ROWS = 512  # a part has at least this many rows (below it the hand-off costs more than it saves)
PARTS_PER_THREAD = 4  # parts a batch is cut into per thread, at most (balance against per-part cost)

_lock = threading.Lock()
_pool: tuple[int, ThreadPoolExecutor] | None = None  # (pid, pool)


def kernel_threads() -> int:
    """Threads a batch may use: ``STAIRGRASP_KERNEL_THREADS`` if set (>= 1), else the cores (at most
    ``MAX_THREADS``)."""
    value = os.environ.get("STAIRGRASP_KERNEL_THREADS")
    if value is not None:
        try:
            n = int(value)
        except ValueError:
            raise ValueError(f"STAIRGRASP_KERNEL_THREADS must be an integer >= 1, got {value!r}") from None
        if n < 1:
            raise ValueError(f"STAIRGRASP_KERNEL_THREADS must be an integer >= 1, got {value!r}")
        return n
    return max(1, min(MAX_THREADS, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                      else os.cpu_count() or 1))


def _executor(n: int) -> ThreadPoolExecutor:
    global _pool
    with _lock:
        if _pool is None or _pool[0] != os.getpid():
            _pool = (os.getpid(), ThreadPoolExecutor(max_workers=max(1, n - 1), thread_name_prefix="kernel"))
        return _pool[1]


def split_rows(n_rows: int, run: Callable[[int, int], np.ndarray]) -> np.ndarray:
    """``run(lo, hi)`` (the kernel on rows lo..hi, returning an array over them) over ``n_rows`` rows in
    contiguous parts on the kernel threads, the parts concatenated in order (one call when the batch is small
    or there is one thread). There are up to ``PARTS_PER_THREAD`` parts a thread, taken in turn by whichever
    thread is free (the calling thread among them), so rows of unequal cost still keep every core busy."""
    threads = kernel_threads()
    parts = min(threads * PARTS_PER_THREAD, n_rows // MIN_ROWS)
    if threads <= 1 or parts <= 1:
        return run(0, n_rows)
    bounds = np.linspace(0, n_rows, parts + 1).astype(np.int64).tolist()
    results: list[np.ndarray | None] = [None] * parts
    taken = iter(range(parts))
    lock = threading.Lock()

    def work() -> None:
        while True:
            with lock:
                k = next(taken, None)
            if k is None:
                return
            results[k] = run(bounds[k], bounds[k + 1])

    pool = _executor(threads)
    futures = [pool.submit(work) for _ in range(min(threads, parts) - 1)]
    work()
    for f in futures:
        f.result()
    return np.concatenate(results)


def in_background(fn: Callable[..., object], *args: object) -> Future | None:
    """``fn(*args)`` started on a kernel thread (a job that releases the GIL, to overlap with the caller's work),
    or None when there is one kernel thread (the caller then runs it itself when it needs the result)."""
    threads = kernel_threads()
    if threads <= 1:
        return None
    return _executor(threads).submit(fn, *args)
