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


class LocalExecutor:
    """``workers`` spawned processes on this machine; in-process when ``workers <= 1`` or one task."""

    name = "local"

    def __init__(self, workers: int = 0) -> None:
        self.workers = int(workers) if workers and workers > 0 else (os.cpu_count() or 1)

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Outcome]]:
        if self.workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                try:
                    yield i, fn(item)
                except Exception as err:  # noqa: BLE001  # handed to the caller, which decides
                    yield i, err
            return
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(self.workers, len(items)), mp_context=ctx) as pool:
            pending: dict[Future[Any], int] = {pool.submit(fn, item): i for i, item in enumerate(items)}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    failed = fut.exception()
                    yield i, (failed if failed is not None else fut.result())

    def close(self) -> None:
        pass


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
