"""One task list, mapped in a process pool with a progress bar: what `m3p bench generate` and
`m3p bench oracle` share.

The pool's workers die with the process that started them, however it ends: each asks the
kernel for SIGKILL when its parent dies (Linux's PR_SET_PDEATHSIG, set first thing in the
worker, then a check that the parent did not die before it was set), and an interrupted map
(an exception, Ctrl-C, the consumer stopping) kills them rather than waiting for the queued
tasks. multiprocessing's resource tracker then exits on its own: it runs until every process
holding its pipe (the parent and the workers) is gone.

An `m3pdsl.executors.Executor` (a Ray cluster, say) takes the map instead where one is given,
or set for a block with `using(executor)` (how `m3p bench generate --executor ray` reaches the
generator's map): its tasks have no time limit here (each solve has its own), and a task that
fails in the executor (its worker crashed) raises, as it would in the local pool.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import signal
from collections.abc import Callable, Iterator
from typing import Any

_EXECUTOR: contextvars.ContextVar[Any] = contextvars.ContextVar("m3p_executor", default=None)


@contextlib.contextmanager
def using(executor: Any) -> Iterator[None]:
    """Run every `map_unordered` of the block on `executor` (None: the local pool)."""
    token = _EXECUTOR.set(executor)
    try:
        yield
    finally:
        _EXECUTOR.reset(token)


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent: int) -> None:
    """Have the kernel SIGKILL this process when its parent dies (Linux; elsewhere nothing), and
    exit now if `parent` (the pid the parent had) is already gone."""
    import ctypes
    import sys

    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"prctl(PR_SET_PDEATHSIG): {os.strerror(err)}")
    if os.getppid() != parent:  # the parent died before the request was made
        os._exit(1)


def _init_worker(parent: int) -> None:
    from m3pdsl.backends.base import quiet_highs_banner

    die_with_parent(parent)
    quiet_highs_banner()


def map_unordered(
    fn: Callable[[Any], dict],
    args: list,
    workers: int,
    progress: bool,
    description: str,
    executor: Any = None,
) -> Iterator[dict]:
    """Yield `fn(a)` for each of `args` as it finishes: in this process when `workers <= 1`,
    else in a pool of `workers` spawned processes (HiGHS's banner kept off their stdout; see
    the module docstring for how they end). With `progress`, a rich bar labelled `description`
    counts the results. With an `executor` (or one set by `using`), the tasks run there (each
    result is still yielded as it finishes; callers key them by index)."""
    from contextlib import nullcontext

    bar: Any = nullcontext()
    if progress and args:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        bar = Progress(
            "[progress.description]{task.description}",
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
        )
    with bar as p:
        job = p.add_task(description, total=len(args)) if p is not None else None
        executor = executor if executor is not None else _EXECUTOR.get()
        if executor is not None:
            results = _executed(fn, args, executor)
        elif workers <= 1:
            results = map(fn, args)
        else:
            results = _pooled(fn, args, workers)
        try:
            for res in results:
                if p is not None:
                    p.advance(job)
                yield res
        finally:  # the pool's own cleanup now, not when the generator is collected
            getattr(results, "close", lambda: None)()


def _executed(fn, args: list, executor: Any) -> Iterator[dict]:
    saved = executor.timeout
    executor.timeout = None  # a generation or an oracle solve carries its own limits
    try:
        for _, outcome, value in executor.imap(fn, [(a,) for a in args]):
            if outcome != "ok":
                raise RuntimeError(f"a task failed in the executor ({outcome}): {value}")
            yield value
    finally:
        executor.timeout = saved


def _pooled(fn, args: list, workers: int) -> Iterator[dict]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(),)
    )
    finished = False
    try:
        for fut in as_completed([pool.submit(fn, a) for a in args]):
            yield fut.result()
        finished = True
    finally:
        if finished:
            pool.shutdown(wait=True)
        else:  # not waiting for the queued tasks: the workers go now
            procs = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                proc.kill()
            for proc in procs:
                proc.join(5)


__all__ = ["die_with_parent", "map_unordered", "using"]
