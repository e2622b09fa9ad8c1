"""Blocks of work in threads: the factor assembly's (and the texel light's) runner, which reports the
share done and lets a cancel stop it between blocks."""
from __future__ import annotations

import os
from collections.abc import Callable

from ..settings import BakeCancelled


def worker_count() -> int:
    """Threads `run_blocks` uses by default: one per CPU, at most 8."""
    return min(os.cpu_count() or 1, 8)


def run_blocks(tasks: list[Callable[[], None]], workers: int, progress: Callable[[float], None] | None,
               should_cancel: Callable[[], bool] | None) -> None:
    """Run tasks in `workers` threads (0: one per CPU, at most 8; numpy and Embree release the GIL).
    The calling thread waits, reports the share done and polls should_cancel every 0.1 s; a cancel
    lets the workers finish their current task, skips the rest and raises BakeCancelled."""
    import threading
    from concurrent.futures import ThreadPoolExecutor, wait

    stop = threading.Event()

    def guarded(task: Callable[[], None]) -> None:
        if not stop.is_set():
            task()

    with ThreadPoolExecutor(max_workers=workers or worker_count()) as pool:
        pending = {pool.submit(guarded, task) for task in tasks}
        total = max(len(pending), 1)
        try:
            while pending:
                finished, pending = wait(pending, timeout=0.1)
                for future in finished:
                    future.result()  # a worker's error surfaces here
                if should_cancel is not None and should_cancel():
                    raise BakeCancelled("bake cancelled")
                if progress is not None:
                    progress(1.0 - len(pending) / total)
        finally:
            stop.set()
