"""Processes under `torchrun`: their ranks, the process group, and the collective
operations training needs (each a no-op for one process).

DDP runs gloo on CPU and nccl on CUDA; rank 0 alone writes files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from typing import Any, Iterator

import torch
from torch import nn


@dataclasses.dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def dist_from_env() -> DistInfo:
    """Rank and world size as set by torchrun (one process when unset)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return DistInfo(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))


@contextlib.contextmanager
def distributed(device_name: str) -> Iterator[DistInfo]:
    """Initialise the process group from torchrun's environment (no-op for one process)."""
    info = dist_from_env()
    if not info.active:
        yield info
        return
    use_cuda = device_name == "cuda" or (device_name == "auto" and torch.cuda.is_available())
    torch.distributed.init_process_group("nccl" if use_cuda else "gloo", rank=info.rank,
                                         world_size=info.world)
    try:
        yield info
    finally:
        torch.distributed.destroy_process_group()


def unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def all_sum(values: list[float], dist: DistInfo, device: torch.device) -> list[float]:
    """`values` summed over the ranks (in float64)."""
    if not dist.active:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    torch.distributed.all_reduce(t)
    return t.tolist()


def all_gather(obj: Any, dist: DistInfo) -> list[Any]:
    """Every rank's `obj`, in rank order."""
    if not dist.active:
        return [obj]
    objs: list[Any] = [None] * dist.world
    torch.distributed.all_gather_object(objs, obj)
    return objs


def average_buffers(model: nn.Module, dist: DistInfo) -> None:
    """Average float buffers (BatchNorm running statistics) over the ranks.

    DDP only copies rank 0's buffers at the start of each forward pass, so after an
    epoch every replica holds statistics of its own shard; the average covers all
    the data and leaves the replicas identical.
    """
    for name, buf in model.named_buffers():
        if buf.is_floating_point() and not name.startswith("body."):  # the body layer is fixed
            torch.distributed.all_reduce(buf)
            buf.div_(dist.world)
