"""One way to spread independent jobs over processes: a spawn pool, or inline with one worker.

Collection, the campaigns and the evaluation all map a module-level function over jobs and
consume the results as they finish. Processes are spawned, never forked: a fork would copy a
pybullet world or a zenoh session's threads into the child.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
from collections.abc import Callable, Iterator, Sequence
from typing import Any


def spawn_map(
    fn: Callable[[Any], Any],
    jobs: Sequence[Any],
    workers: int,
    *,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> Iterator[Any]:
    """`fn(job)` of every job, yielded as each finishes (inline, in order, with one worker or
    one job). `initializer(*initargs)` runs once per process first. A consumer that stops early
    (an error, Ctrl-C) cancels the jobs not started yet."""
    if workers <= 1 or len(jobs) <= 1:
        if initializer is not None:
            initializer(*initargs)
        yield from map(fn, jobs)
        return
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(
        workers, mp_context=ctx, initializer=initializer, initargs=initargs
    ) as pool:
        futures = [pool.submit(fn, job) for job in jobs]
        try:
            for future in cf.as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()
