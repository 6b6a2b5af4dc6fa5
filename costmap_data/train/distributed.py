"""Training across processes: rank and world size from torchrun, CPU threads, the device, reductions, digests.

One process (``WORLD_SIZE`` unset or 1) is the degenerate case: every reduction returns its input.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass

import torch

from costmap_data.train.config import TrainConfig


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def dist_from_env() -> DistInfo:
    """Rank and world size from torchrun's environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``)."""
    if "RANK" in os.environ and int(os.environ.get("WORLD_SIZE", "1")) > 1:
        return DistInfo(int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ.get("LOCAL_RANK", 0)))
    return DistInfo()


def cpu_threads(workers: int) -> int:
    """Torch threads per training process on a CPU: the cores this process may use, shared among the processes
    of this machine (torchrun's ``LOCAL_WORLD_SIZE``), minus one per loading worker, at least 1.

    Oversubscribing hurts badly: measured on a busy 2-core machine, 2 threads took 40 s where 1 took 17 s.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    local = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    return max(1, cores // local - workers)


def train_device(cfg: TrainConfig, dist: DistInfo) -> torch.device:
    """The package's device resolver (:func:`costmap_data.inference.resolve_device`); CUDA: this rank's GPU."""
    from costmap_data.inference import resolve_device

    if resolve_device(cfg.device.value) == "cuda":
        return torch.device("cuda", dist.local_rank)
    return torch.device("cpu")


def all_mean(values: list[float], dist: DistInfo, device: torch.device) -> list[float]:
    if dist.world_size == 1:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    torch.distributed.all_reduce(t)
    return (t / dist.world_size).tolist()


def all_sum(values: list[float], dist: DistInfo, device: torch.device) -> list[float]:
    if dist.world_size == 1:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    torch.distributed.all_reduce(t)
    return t.tolist()


def param_digest(model: torch.nn.Module) -> str:
    """sha256 over the parameters' bytes in state-dict order."""
    h = hashlib.sha256()
    for name, t in model.state_dict().items():
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
