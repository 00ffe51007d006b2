"""Where the heavy maps run: one host (`LocalExecutor`) or a Ray cluster (`RayExecutor`).

Every heavy job here is a map of independent solves (a bench sample, an oracle re-solve, a
model answer's score, a GRPO completion's score). An `Executor` runs `fn(*args)` for each tuple
of a list and yields `(index, outcome, value)` as tasks finish, outcome "ok" (value: the
result), "error" (the exception's text), "timeout", "memory" or "crashed": the contract of
`m3pdsl.lm.pool.KillablePool.imap`, which is the local executor.

`RayExecutor` keeps every guarantee of the local pool: it starts one Ray actor per worker
(one CPU each, anywhere in the cluster) and each actor hosts a one-worker `KillablePool` on
its node, so a task runs exactly as locally, in a spawned process of its own session with the
address-space limit, the per-task wall-clock limit (a task past it has its process group
killed and scores 0), crash isolation (a worker that dies costs its task only) and, for Python
answers, the sandbox (`run_program` runs inside the task, on the worker's node). The driver
watches each actor too: an actor that does not answer within the task's limit plus
`ACTOR_GRACE_S` is killed (`ray.kill`) and replaced, its task "timeout"; an actor that dies
(its node lost, say) is replaced and its task "crashed". Results carry their index, so a
caller writes them in the order asked whatever the finishing order.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol, runtime_checkable

from m3pdsl.lm.pool import KillablePool

EXECUTORS = ("local", "ray")
ACTOR_GRACE_S = 30.0  # past a task's own limit, before the driver kills an actor that hangs
ACTOR_START_S = 300.0  # an actor's first answer (its node imports the solver stack)


@runtime_checkable
class Executor(Protocol):
    """A map of tasks with per-task limits; see the module docstring."""

    n: int  # workers
    timeout: float | None  # wall-clock seconds a task (None: no limit)
    memory: int | None  # address space of a worker, bytes (None: unknown here)

    def imap(
        self, fn: Callable, arglist: Iterable[tuple], on_done: Callable[[], None] | None = None
    ) -> Iterator[tuple[int, str, Any]]: ...

    def close(self) -> None: ...


class LocalExecutor(KillablePool):
    """This host's killable pool (`KillablePool`), under the executor's name."""


def _reachable(address: str, timeout: float = 5.0) -> None:
    """A cluster address `HOST:PORT` that answers a TCP connection, else ConnectionError (Ray's
    own `init` waits on an unreachable address without end)."""
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"a Ray address is HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as err:
        raise ConnectionError(f"no Ray cluster answers at {address}: {err}") from None


def _by_value(blob: bytes) -> Any:
    """Run a task pickled by value (a function defined in a script or a test, say)."""
    import ray.cloudpickle

    fn, args = ray.cloudpickle.loads(blob)
    return fn(*args)


class _Node:
    """The Ray actor: a one-worker `KillablePool` on whichever node Ray placed it."""

    def __init__(self, timeout: float | None, memory: int | None):
        self.pool = KillablePool(1, timeout, memory)

    def run(self, fn: Callable, args: tuple, timeout: float | None) -> tuple[str, Any]:
        import pickle

        self.pool.timeout = timeout
        try:  # a module's function goes by name, as locally
            pickle.dumps((fn, args))
        except (pickle.PicklingError, AttributeError, TypeError):  # else by value
            import ray.cloudpickle

            fn, args = _by_value, (ray.cloudpickle.dumps((fn, args)),)
        for _, outcome, value in self.pool.imap(fn, [args]):
            return outcome, value
        return "crashed", "no result"  # unreachable: one task gives one result

    def pids(self) -> list[int]:
        """This actor's pid and its pool worker's (started here if none is yet): for tests."""
        if not self.pool._workers:
            self.pool._workers.append(self.pool._start())
        return [os.getpid(), *(w.proc.pid for w in self.pool._workers)]

    def memory(self) -> int:
        return self.pool.memory

    def shutdown(self) -> None:
        self.pool.close()


class RayExecutor:
    """`workers` Ray actors (one CPU each) on the cluster at `address` (None: the one this
    process is connected to, else a local one Ray starts; "auto": a running cluster found
    from this node); `timeout` seconds a task (None: no limit); `memory` bytes of address
    space a worker (None: `KillablePool`'s default on each node)."""

    def __init__(
        self,
        workers: int = 2,
        timeout: float | None = 60.0,
        memory: int | None = None,
        address: str | None = None,
    ):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        try:
            import ray
        except ImportError:
            raise RuntimeError("the Ray executor needs ray: pip install 'm3pdsl[ray]'") from None
        self._ray = ray
        self._own = False
        if address not in (None, "auto") and not ray.is_initialized():
            _reachable(address)
        if not ray.is_initialized():
            # the package comes from the installed environment on every node: nothing shipped
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
            self._own = True
        self.n = workers
        self.timeout = timeout
        self._memory = memory
        self._cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Node)
        self._actors: list[Any] = []
        self.memory: int | None = memory

    def _start(self) -> Any:
        return self._cls.remote(self.timeout, self._memory)

    def _kill(self, actor: Any) -> None:
        with contextlib.suppress(Exception):  # already gone
            self._ray.kill(actor, no_restart=True)

    def imap(
        self, fn: Callable, arglist: Iterable[tuple], on_done: Callable[[], None] | None = None
    ) -> Iterator[tuple[int, str, Any]]:
        """Run `fn(*args)` for each tuple on the cluster; yields `(index, outcome, value)` as
        tasks finish."""
        ray = self._ray
        from ray.exceptions import GetTimeoutError, RayActorError, RayError, RayTaskError

        pending = list(enumerate(arglist))[::-1]
        while len(self._actors) < min(self.n, len(pending)):
            self._actors.append(self._start())
        fn_ref = ray.put(fn)  # shipped once, not with every task
        limit = self.timeout
        inflight: dict[Any, tuple[int, int, float]] = {}  # ref -> (slot, index, deadline)
        fresh = [True] * len(self._actors)  # a new actor may take minutes to start
        try:
            while pending or inflight:
                busy = {slot for slot, _, _ in inflight.values()}
                for slot in range(len(self._actors)):
                    if slot in busy or not pending:
                        continue
                    idx, args = pending.pop()
                    ref = self._actors[slot].run.remote(fn_ref, args, limit)
                    grace = ACTOR_GRACE_S + (ACTOR_START_S if fresh[slot] else 0.0)
                    deadline = time.monotonic() + (limit + grace if limit else 1e18)
                    inflight[ref] = (slot, idx, deadline)
                    fresh[slot] = False
                wait_s = max(0.0, min(d for _, _, d in inflight.values()) - time.monotonic())
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=min(wait_s, 60.0))
                now = time.monotonic()
                for ref in list(inflight):
                    slot, idx, deadline = inflight[ref]
                    if ref in ready:
                        try:
                            outcome, value = ray.get(ref, timeout=60)
                        except (RayActorError, GetTimeoutError) as err:
                            self._kill(self._actors[slot])
                            self._actors[slot] = self._start()
                            fresh[slot] = True
                            outcome, value = (
                                "crashed",
                                f"the Ray worker died ({type(err).__name__})",
                            )
                        except RayTaskError as err:  # the actor's own code failed
                            outcome, value = "error", str(err)[:2000]
                        except RayError as err:
                            self._kill(self._actors[slot])
                            self._actors[slot] = self._start()
                            fresh[slot] = True
                            outcome, value = "crashed", f"{type(err).__name__}: {err}"[:2000]
                    elif now >= deadline:
                        self._kill(self._actors[slot])
                        self._actors[slot] = self._start()
                        fresh[slot] = True
                        outcome, value = "timeout", f"stopped after {limit:g} s (Ray worker hung)"
                    else:
                        continue
                    del inflight[ref]
                    if on_done is not None:
                        on_done()
                    yield idx, outcome, value
        finally:
            if inflight:  # the consumer stopped: the busy actors go, their tasks with them
                for slot, _, _ in inflight.values():
                    self._kill(self._actors[slot])
                    self._actors[slot] = self._start()

    def pids(self) -> list[int]:
        """The pids of every actor and its pool worker (all on this node in a local cluster)."""
        while len(self._actors) < self.n:
            self._actors.append(self._start())
        return [p for a in self._actors for p in self._ray.get(a.pids.remote(), timeout=300)]

    def close(self) -> None:
        ray = self._ray
        refs = [a.shutdown.remote() for a in self._actors]
        if refs:
            with contextlib.suppress(Exception):
                ray.wait(refs, num_returns=len(refs), timeout=10)
        for a in self._actors:
            self._kill(a)
        self._actors = []
        if self._own and ray.is_initialized():
            ray.shutdown()
            self._own = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_executor(
    kind: str = "local",
    workers: int = 2,
    timeout: float | None = 60.0,
    memory: int | None = None,
    address: str | None = None,
) -> Executor:
    """The executor `kind` ("local" or "ray"); `address` is Ray's (local: must be None)."""
    if kind == "local":
        if address is not None:
            raise ValueError("--address is for the Ray executor (--executor ray)")
        return LocalExecutor(workers, timeout, memory)
    if kind == "ray":
        return RayExecutor(workers, timeout, memory, address)
    raise ValueError(f"unknown executor {kind!r}; use {', '.join(EXECUTORS)}")


__all__ = ["EXECUTORS", "Executor", "LocalExecutor", "RayExecutor", "make_executor"]
