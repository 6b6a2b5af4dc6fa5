"""Ray tasks as an :class:`~costmap_data.executor.base.Executor` (extra ``costmap-data[ray]``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

from costmap_data.errors import ConfigError


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    """The one Ray task function: ``fn`` may be any picklable callable (a function, a callable object)."""
    return fn(item)


class RayExecutor:
    """Each item is one Ray task (``num_cpus=1``) on the cluster at ``address``; lost workers are retried.

    ``address``: ``"auto"`` (the cluster this machine joined with ``ray start``), ``"HOST:PORT"`` of a head node,
    or ``None`` (connect to ``RAY_ADDRESS`` when set, else start a private local cluster of ``workers`` CPUs).
    Application errors (a bad input file) are not retried: they are returned like the local executor's.
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int = 0, max_retries: int = 3) -> None:
        try:
            import ray
        except ImportError as err:
            raise ConfigError("--executor ray needs Ray: pip install 'costmap-data[ray]'") from err
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"address": address, "log_to_driver": False, "include_dashboard": False}
            if address is None and workers > 0:
                kwargs["num_cpus"] = workers
            try:
                ray.init(**kwargs)
            except ConnectionError as err:
                raise ConfigError(f"cannot reach the Ray cluster at {address!r}: {err}",
                                  hint="start it with `ray start --head` or pass --ray-address HOST:PORT") from err
            self._owns = True
        self.max_retries = int(max_retries)
        self.workers = int(ray.cluster_resources().get("CPU", 1))

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        remote = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(_call)
        refs = {remote.remote(fn, item): i for i, item in enumerate(items)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                i = refs.pop(ref)
                try:
                    yield i, ray.get(ref)
                except ray.exceptions.RayTaskError as err:  # the task raised: hand back the original error
                    cause = err.cause if isinstance(getattr(err, "cause", None), BaseException) else err
                    yield i, cause

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()
            self._owns = False
