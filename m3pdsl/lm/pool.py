"""A process pool whose tasks can be killed: per-task wall-clock limits, crash isolation.

`concurrent.futures` cannot stop a running task, and model answers are untrusted: a mission
that asks for thousands of regions, a program that loops. Here each worker is a spawned
process in a session of its own, kept warm across tasks (the solver stack is imported once);
a task past its limit gets its worker's whole process group killed and the worker replaced,
and a worker that dies takes only its own task with it. Results come back as
`(index, outcome, value)` with outcome "ok", "error" (the exception's text), "timeout" or
"crashed".
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

STARTUP_S = 120.0


def _serve(conn: Connection) -> None:
    from m3pdsl.backends.base import quiet_highs_banner

    with contextlib.suppress(OSError):
        os.setsid()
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
            conn.send(("ok", fn(*args)))
        except BaseException as err:  # a task's failure is its result, never the worker's end
            tb = traceback.format_exception_only(type(err), err)
            conn.send(("error", "".join(tb).strip()[:2000]))


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    task: int | None = None
    deadline: float = 0.0


class KillablePool:
    """`workers` processes; `timeout` seconds a task (None: no limit)."""

    def __init__(self, workers: int = 2, timeout: float | None = 60.0):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.n = workers
        self.timeout = timeout
        self._ctx = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []

    def _start(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_serve, args=(child,), daemon=True)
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
) -> list[dict]:
    """Score `(sample, answer text)` pairs in parallel; the scores in order. `timeout` (default
    `2 * time_limit + 30`) is the wall-clock limit of one scoring, compile and solve included;
    an answer past it, or one whose worker crashed, scores as not executable. Pass a `pool` to
    keep its workers warm across calls (training does)."""
    from m3pdsl.lm.score import failed_score, score_completion

    limit = timeout if timeout is not None else 2 * time_limit + 30
    out: list[dict | None] = [None] * len(jobs)
    args = [(s, t, fmt, time_limit, isolation) for s, t in jobs]
    own = pool is None
    pool = pool or KillablePool(workers, limit)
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


__all__ = ["KillablePool", "score_many"]
