"""Blocks of work in threads: the factor assembly's (and the texel light's) runner, which reports the
share done and lets a cancel stop it between blocks."""
from __future__ import annotations

import os
import time
from collections.abc import Callable

from ..settings import BakeCancelled

PARTLY_DONE = 0.95  # of a task under way, at most, in the share done


def worker_count() -> int:
    """Threads `run_blocks` uses by default: one per CPU, at most 8."""
    return min(os.cpu_count() or 1, 8)


def run_blocks(tasks: list[Callable[[], None]], workers: int, progress: Callable[[float], None] | None,
               should_cancel: Callable[[], bool] | None, sizes: list[float] | None = None) -> None:
    """Run tasks in `workers` threads (0: one per CPU, at most 8; numpy and Embree release the GIL).
    The calling thread waits, reports the share done and polls should_cancel every 0.1 s; a cancel
    lets the workers finish their current task, skips the rest and raises BakeCancelled.

    The share done is of the tasks' `sizes` (their work, in any unit; by default one each), and
    counts the tasks under way too, each by its time so far over what its size took the finished
    (at most PARTLY_DONE of a task; none before a task has finished): tasks run side by side, so
    when the first of a thread's worth ends the others are nearly done as well, not untouched, and
    the pace a caller sees is the work's."""
    import threading
    from concurrent.futures import ThreadPoolExecutor, wait

    stop = threading.Event()

    began: dict[int, float] = {}  # by task number: when it started
    took: dict[int, float] = {}  # by task number, once over: how long it took

    def guarded(number: int, task: Callable[[], None]) -> None:
        if not stop.is_set():
            began[number] = time.perf_counter()
            task()
            took[number] = time.perf_counter() - began[number]

    weights = [1.0] * len(tasks) if sizes is None else [float(size) for size in sizes]
    with ThreadPoolExecutor(max_workers=workers or worker_count()) as pool:
        pending = {pool.submit(guarded, number, task) for number, task in enumerate(tasks)}
        try:
            while pending:
                finished, pending = wait(pending, timeout=0.1)
                for future in finished:
                    future.result()  # a worker's error surfaces here
                if should_cancel is not None and should_cancel():
                    raise BakeCancelled("bake cancelled")
                if progress is not None:
                    progress(_share_done(weights, began, dict(took)))
        finally:
            stop.set()


def _share_done(sizes: list[float], began: dict[int, float], took: dict[int, float]) -> float:
    """The share of the tasks' `sizes` done: of those that took their time (`took`, by task number),
    and of those under way (begun, not over) each by its time so far over what its size took those
    (run_blocks)."""
    total = sum(sizes)
    if total <= 0:
        return 1.0 if len(took) == len(sizes) else 0.0
    done = sum(sizes[number] for number in took)
    per_size = sum(took.values()) / done if done > 0 else 0.0
    if per_size > 0:
        now = time.perf_counter()
        done += sum(sizes[number] * min((now - at) / (per_size * sizes[number]), PARTLY_DONE)
                    for number, at in list(began.items()) if number not in took and sizes[number] > 0)
    return min(done / total, 1.0)
