"""A process pool whose tasks can be killed: per-task wall-clock limits, crash isolation.

`concurrent.futures` cannot stop a running task, and model answers are untrusted: a mission
that asks for thousands of regions, a program that loops. Here each worker is a spawned
process in a session of its own, kept warm across tasks (the solver stack is imported once);
a task past its limit gets its worker's whole process group killed and the worker replaced,
and a worker that dies takes only its own task with it. Results come back as
`(index, outcome, value)` with outcome "ok", "error" (the exception's text), "timeout",
"memory" or "crashed".

Each worker's address space is capped (`RLIMIT_AS`, soft and hard; `worker_memory`): by default
`DEFAULT_MEMORY`, less where the memory available now over the workers is less, but not below
`FLOOR_MEMORY` (what the solver stack maps); a limit asked for is cut to the memory available
over the workers. An address space bounds what a worker can hold, so an answer that asks for
more fails with a MemoryError in its worker instead of growing until the kernel kills
something: a task whose MemoryError (or a refused mapping: `_out_of_memory`) is not caught is
outcome "memory" and its worker is replaced (a heap that ran out is not trusted for the next
task). No CPU limit is set: the wall-clock limit holds every task, and a warm worker's CPU time
adds up over its tasks.

Workers die with their parent: a worker started from the main thread asks the kernel for
SIGKILL when its parent goes (`PR_SET_PDEATHSIG`; the kernel ties that to the starting thread,
so a worker started from another thread does not ask), and every worker watches its parent
(`getppid`, every `WATCH_S` s) and kills its own process group when the parent is gone, so a
SIGKILLed parent leaves no worker behind, even one in the middle of a task.
"""

from __future__ import annotations

import contextlib
import errno
import multiprocessing
import os
import resource
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

STARTUP_S = 120.0
DEFAULT_MEMORY = 4 << 30  # bytes of address space a worker may map
MIN_MEMORY = 256 << 20  # the least a caller may ask for
FLOOR_MEMORY = 3 << 30  # the least the default gives: drake alone maps ~1.8 GB when imported
WATCH_S = 0.5
MALLOC_ARENAS = 4
_PR_SET_PDEATHSIG = 1
_M_ARENA_MAX = -8


def available_memory() -> int | None:
    """Bytes of memory available now (`MemAvailable` of /proc/meminfo); None where unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def worker_memory(memory: int | None, workers: int) -> int:
    """The address-space limit of each of `workers` workers, in bytes: `memory` (None:
    `DEFAULT_MEMORY`), at most the memory available now over the workers (but the default not
    below `FLOOR_MEMORY`, what a worker needs to import the solver stack and score)."""
    if memory is not None and (isinstance(memory, bool) or memory < MIN_MEMORY):
        raise ValueError(f"memory must be at least {MIN_MEMORY >> 20} MiB, got {memory!r} bytes")
    want = DEFAULT_MEMORY if memory is None else int(memory)
    avail = available_memory()
    if avail is not None:
        share = avail // max(1, workers)
        want = min(want, share if memory is not None else max(share, FLOOR_MEMORY))
    return want


def _die_with(parent: int, deathsig: bool) -> None:
    """Make this worker die with `parent` (see the module docstring)."""
    if deathsig:
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent went while this worker started
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_S)
        if os.getpgrp() == os.getpid():  # its own group (setsid): the worker and its children
            with contextlib.suppress(OSError):
                os.killpg(os.getpgrp(), signal.SIGKILL)
        os._exit(1)

    threading.Thread(target=watch, name="m3p-watch-parent", daemon=True).start()


def _out_of_memory(err: BaseException) -> bool:
    """A MemoryError, or the kernel refusing a mapping (ENOMEM: a shared library that cannot be
    mapped any more is an ImportError saying so)."""
    if isinstance(err, MemoryError):
        return True
    if isinstance(err, OSError) and err.errno == errno.ENOMEM:
        return True
    text = str(err)
    return isinstance(err, ImportError) and (
        "failed to map segment" in text or "Cannot allocate memory" in text
    )


def _few_arenas() -> None:
    """At most `MALLOC_ARENAS` malloc arenas: glibc reserves 64 MB of address space for each
    thread's arena (up to 8 a core), which counts against RLIMIT_AS on a many-core machine
    though little of it is ever used."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL(None).mallopt(_M_ARENA_MAX, MALLOC_ARENAS)


def _serve(
    conn: Connection, memory: int | None = None, parent: int | None = None, deathsig: bool = False
) -> None:
    with contextlib.suppress(OSError):
        os.setsid()
    if parent is not None:
        _die_with(parent, deathsig)
    if memory is not None:
        _few_arenas()
        with contextlib.suppress(ValueError, OSError):  # never above a hard limit set before
            hard = resource.getrlimit(resource.RLIMIT_AS)[1]
            if hard != resource.RLIM_INFINITY:
                memory = min(memory, hard)
            resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    from m3pdsl.backends.base import quiet_highs_banner

    quiet_highs_banner()  # the worker shares the parent's stdout, which may be JSON
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        fn, args = msg
        try:
            result = fn(*args)
        except BaseException as err:  # a task's failure is its result, never the worker's end
            if _out_of_memory(err):
                # the task's address space ran out: say so and end, the parent starts a fresh one
                limit = "" if memory is None else f" of {memory / (1 << 30):.3g} GiB"
                detail = f" ({type(err).__name__}: {err})" if str(err) else ""
                with contextlib.suppress(BaseException):
                    conn.send(("memory", f"out of the worker's memory limit{limit}{detail}"[:2000]))
                os._exit(3)
            tb = traceback.format_exception_only(type(err), err)
            conn.send(("error", "".join(tb).strip()[:2000]))
        else:
            try:
                conn.send(("ok", result))
            except MemoryError:
                with contextlib.suppress(BaseException):
                    conn.send(("memory", "out of the worker's memory limit sending the result"))
                os._exit(3)


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    task: int | None = None
    deadline: float = 0.0


class KillablePool:
    """`workers` processes; `timeout` seconds a task (None: no limit); `memory` bytes of
    address space a worker (None: the default of `worker_memory`; the limit used is
    `self.memory`)."""

    def __init__(self, workers: int = 2, timeout: float | None = 60.0, memory: int | None = None):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.n = workers
        self.timeout = timeout
        self.memory = worker_memory(memory, workers)
        self._ctx = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []

    def _start(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        deathsig = threading.current_thread() is threading.main_thread()
        proc = self._ctx.Process(
            target=_serve, args=(child, self.memory, os.getpid(), deathsig), daemon=True
        )
        proc.start()
        child.close()
        # a task's clock starts once its worker is up: a spawn on a busy machine takes seconds
        try:
            ready = parent.poll(STARTUP_S) and parent.recv() == "ready"
        except (EOFError, OSError):  # it died while starting (an import failed, say)
            ready = False
        if not ready:
            proc.kill()
            raise RuntimeError(
                f"a pool worker did not start within {STARTUP_S:g} s "
                f"(exit code {proc.exitcode}); is the caller's main module import-safe?"
            )
        return _Worker(proc, parent)

    def _kill(self, w: _Worker) -> None:
        for how in (lambda: os.killpg(w.proc.pid, signal.SIGKILL), w.proc.kill):
            with contextlib.suppress(ProcessLookupError, PermissionError, OSError):
                how()
        w.proc.join(5)
        w.conn.close()

    def imap(
        self, fn: Callable, arglist: Iterable[tuple], on_done: Callable[[], None] | None = None
    ) -> Iterator[tuple[int, str, Any]]:
        """Run `fn(*args)` for each tuple; yields `(index, outcome, value)` as tasks finish."""
        pending = list(enumerate(arglist))[::-1]
        while len(self._workers) < min(self.n, len(pending)):
            self._workers.append(self._start())
        busy = 0
        while pending or busy:
            for i, w in enumerate(self._workers):
                if w.task is None and pending:
                    idx, args = pending.pop()
                    try:
                        w.conn.send((fn, args))
                    except (BrokenPipeError, OSError):
                        self._kill(w)
                        self._workers[i] = w = self._start()
                        w.conn.send((fn, args))
                    w.task = idx
                    w.deadline = time.monotonic() + (self.timeout or 1e18)
                    busy += 1
            live = [w for w in self._workers if w.task is not None]
            now = time.monotonic()
            wait_s = max(0.0, min(w.deadline for w in live) - now) if live else 0.0
            ready = wait([w.conn for w in live], timeout=min(wait_s, 3600.0))
            now = time.monotonic()
            for i, w in enumerate(self._workers):
                if w.task is None:
                    continue
                idx = w.task
                if w.conn in ready:
                    try:
                        outcome, value = w.conn.recv()
                    except (EOFError, OSError):
                        code = w.proc.exitcode
                        self._kill(w)
                        self._workers[i] = self._start()
                        outcome, value = "crashed", f"the worker died (exit code {code})"
                    else:
                        w.task = None
                        if outcome == "memory":  # the worker ends: start a fresh one
                            self._kill(w)
                            self._workers[i] = self._start()
                elif now >= w.deadline:
                    self._kill(w)
                    self._workers[i] = self._start()
                    outcome, value = "timeout", f"stopped after {self.timeout:g} s"
                else:
                    continue
                busy -= 1
                if on_done is not None:
                    on_done()
                yield idx, outcome, value

    def close(self) -> None:
        for w in self._workers:
            with contextlib.suppress(BrokenPipeError, OSError):
                w.conn.send(None)
        for w in self._workers:
            w.proc.join(2)
            if w.proc.is_alive():
                self._kill(w)
        self._workers = []

    def __enter__(self) -> KillablePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def score_many(
    jobs: list[tuple[dict, str]],
    fmt: str = "dsl",
    *,
    workers: int = 2,
    time_limit: float = 30.0,
    timeout: float | None = None,
    isolation: str = "auto",
    progress: bool = False,
    description: str = "scoring",
    pool: KillablePool | None = None,
    memory: int | None = None,
) -> list[dict]:
    """Score `(sample, answer text)` pairs in parallel; the scores in order. `timeout` (default
    `2 * time_limit + 30`) is the wall-clock limit of one scoring, compile and solve included;
    `memory` the address space of a worker (`KillablePool`). An answer past the time, one that
    ran out of the memory, or one whose worker crashed scores as not executable, its `error`
    starting with "timeout:", "memory:" or "crashed:". Pass a `pool` to keep its workers warm
    across calls (training does; `memory` is then the pool's)."""
    from m3pdsl.lm.score import failed_score, score_completion

    limit = timeout if timeout is not None else 2 * time_limit + 30
    out: list[dict | None] = [None] * len(jobs)
    args = [(s, t, fmt, time_limit, isolation) for s, t in jobs]
    own = pool is None
    pool = pool or KillablePool(workers, limit, memory)
    pool.timeout = limit
    bar = None
    if progress and jobs:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=description, unit="answer")
    try:
        t0 = time.monotonic()
        for idx, outcome, value in pool.imap(
            score_completion, args, None if bar is None else lambda: bar.update(1)
        ):
            sample = jobs[idx][0]
            if outcome == "ok":
                out[idx] = value
            else:
                out[idx] = failed_score(sample, fmt, f"{outcome}: {value}", time.monotonic() - t0)
    finally:
        if bar is not None:
            bar.close()
        if own:
            pool.close()
    return [o for o in out if o is not None]


__all__ = ["DEFAULT_MEMORY", "KillablePool", "available_memory", "score_many", "worker_memory"]
