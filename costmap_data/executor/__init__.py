"""Where a stage's independent pieces of work run: a local process pool (the default) or a Ray cluster.

A stage cuts its work into tasks (one per run, or per chunk of a long run) and hands them to an :class:`Executor`:
``for index, outcome in executor.run(fn, items)`` yields each task's result, or the exception it raised, as tasks
finish. ``fn`` and the items must pickle (module-level functions, plain data). Tasks read and write files by
path, so with Ray every node must see the same paths (a shared disk / NFS mount at the same place on every
machine); results travel back to the caller, files do not.

* :class:`LocalExecutor` (``--executor local``): ``workers`` processes forked from a fork server that imported
  the stage's modules once (``spawn`` where there is no fork server), or the calling process itself when
  ``workers <= 1`` or there is only one task. Needs nothing beyond the package.
* :class:`~costmap_data.executor.ray_executor.RayExecutor` (``--executor ray``, extra ``costmap-data[ray]``):
  each task is a Ray task on the cluster at ``--ray-address`` (``auto``: the cluster this machine joined; none:
  a private local cluster). A task whose worker process or node dies is retried (``max_retries``); the tasks are
  deterministic, so a retried task writes the same files. Ray is imported only here.
"""

from __future__ import annotations

from costmap_data.executor.base import EXECUTORS, Executor, LocalExecutor, make_executor

__all__ = ["EXECUTORS", "Executor", "LocalExecutor", "make_executor"]
