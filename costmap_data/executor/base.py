"""The executor interface and the local process pool (see :mod:`costmap_data.executor`)."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from costmap_data.errors import ConfigError

EXECUTORS = ("local", "ray")
"""Names accepted by ``--executor``."""

Outcome = Any
"""A task's return value, or the :class:`BaseException` it raised."""


class Executor(Protocol):
    """Runs independent tasks ``fn(item)``; yields ``(index into items, result or raised exception)``."""

    name: str
    workers: int
    """How many tasks may run at once (for a cluster: its CPUs)."""

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Outcome]]: ...

    def close(self) -> None: ...


START_METHOD = os.environ.get("COSTMAP_DATA_START_METHOD", "forkserver")
"""How :class:`LocalExecutor` starts its worker processes. ``forkserver`` (default where the platform has it): a
single-threaded server process imports ``preload`` once and forks every worker from it, so workers neither inherit
the caller's threads (as ``fork`` would) nor import the package each (as ``spawn`` does, ~0.5 CPU-s per worker).
``spawn`` elsewhere, or when the environment variable says so."""


def _context(preload: Sequence[str]) -> Any:
    method = START_METHOD if START_METHOD in multiprocessing.get_all_start_methods() else "spawn"
    ctx = multiprocessing.get_context(method)
    if method == "forkserver" and preload:
        # "__main__" too, or every forked worker imports the caller's main script again (the CLI: typer, rich)
        ctx.set_forkserver_preload(["__main__", *preload])  # takes effect when the per-process server starts
    return ctx


def _stop_forkserver() -> None:
    """Stop this process's fork server and wait for it: it reaped the workers, so their CPU time is counted
    among this process's children (``RUSAGE_CHILDREN``, as with spawned workers), and no idle server lingers.
    The next pool starts a fresh one (with the preload of its executor)."""
    from multiprocessing import forkserver

    stop = getattr(getattr(forkserver, "_forkserver", None), "_stop", None)
    if stop is not None:
        stop()


class LocalExecutor:
    """``workers`` processes on this machine (started by :data:`START_METHOD`); in-process when ``workers <= 1``
    or one task. ``preload``: modules the workers import before their first task (the stage's task module)."""

    name = "local"

    def __init__(self, workers: int = 0, preload: Sequence[str] = ()) -> None:
        self.workers = int(workers) if workers and workers > 0 else (os.cpu_count() or 1)
        self.preload = tuple(preload)

    def start(self) -> None:
        """Start the fork server now (when :meth:`run` will use one), so that it imports ``preload`` while the
        caller still prepares its tasks, instead of after; :meth:`run` or :meth:`close` stops it."""
        if self.workers > 1:
            ctx = _context(self.preload)
            if ctx.get_start_method() == "forkserver":
                from multiprocessing import forkserver

                forkserver.ensure_running()

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Outcome]]:
        if self.workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                try:
                    yield i, fn(item)
                except Exception as err:  # noqa: BLE001  # handed to the caller, which decides
                    yield i, err
            return
        ctx = _context(self.preload)
        try:
            with ProcessPoolExecutor(max_workers=min(self.workers, len(items)), mp_context=ctx) as pool:
                pending: dict[Future[Any], int] = {pool.submit(fn, item): i for i, item in enumerate(items)}
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = pending.pop(fut)
                        failed = fut.exception()
                        yield i, (failed if failed is not None else fut.result())
        finally:
            if ctx.get_start_method() == "forkserver":
                _stop_forkserver()

    def close(self) -> None:
        """Stop a fork server :meth:`start` left running (no tasks were run); nothing otherwise."""
        if self.workers > 1 and _context(()).get_start_method() == "forkserver":
            _stop_forkserver()


def make_executor(kind: str = "local", workers: int = 0, address: str | None = None,
                  max_retries: int = 3) -> Executor:
    """The executor named ``kind`` (``local`` | ``ray``); ``address`` is Ray's (``auto``, ``HOST:PORT``, none)."""
    if kind == "local":
        if address:
            raise ConfigError("--ray-address needs --executor ray")
        return LocalExecutor(workers)
    if kind == "ray":
        from costmap_data.executor.ray_executor import RayExecutor

        return RayExecutor(address=address, workers=workers, max_retries=max_retries)
    raise ConfigError(f"unknown executor {kind!r} (choose one of: {', '.join(EXECUTORS)})")
