"""One task list, mapped in a process pool with a progress bar: what `m3p bench generate` and
`m3p bench oracle` share."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any


def map_unordered(
    fn: Callable[[Any], dict],
    args: list,
    workers: int,
    progress: bool,
    description: str,
) -> Iterator[dict]:
    """Yield `fn(a)` for each of `args` as it finishes: in this process when `workers <= 1`,
    else in a pool of `workers` spawned processes (HiGHS's banner kept off their stdout). With
    `progress`, a rich bar labelled `description` counts the results."""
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
        results = map(fn, args) if workers <= 1 else _pooled(fn, args, workers)
        for res in results:
            if p is not None:
                p.advance(job)
            yield res


def _pooled(fn, args: list, workers: int) -> Iterator[dict]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from m3pdsl.backends.base import quiet_highs_banner

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=quiet_highs_banner
    ) as pool:
        for fut in as_completed([pool.submit(fn, a) for a in args]):
            yield fut.result()


__all__ = ["map_unordered"]
