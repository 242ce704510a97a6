"""Splitting categories across processes with PyTorch's own distributed runtime.

``torchrun --nproc_per_node=N train.py ...`` (or multi-node through torchrun's usual
rendezvous flags) starts N copies of the run. Each process fits a disjoint share of the
categories; rank 0 gathers the per-category results and writes the single ``metrics.json``
and TensorBoard run. Every group is seeded from (seed, group name) alone, so the numbers do
not depend on the number of processes.

The backend is gloo on CPU and nccl on CUDA (each process then uses ``cuda:LOCAL_RANK``).
On CPU each process is given ``cores // local_world_size`` intra-op threads, so that N
processes do not oversubscribe the machine (the run's ``threads`` setting overrides this).

Every rank leaves the group together (:meth:`DistContext.close`: a barrier, then
``destroy_process_group``) right after the gather of the results, before rank 0 writes
anything: a rank that tears its side down while another still holds the group open can
take the job down with SIGABRT (``train.py`` then also skips the interpreter's teardown under
torchrun: ``os._exit`` once everything is written). A rank that fails exits with an error, and torchrun then
stops the remaining workers; any collective waits at most :data:`TIMEOUT` for the other
ranks in any case.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist

__all__ = ["DistContext", "assign_groups", "TIMEOUT"]

#: How long a collective (the gather waits for the slowest rank's whole share of the fit)
#: may wait for the other ranks before it fails: torch's own default, written out.
TIMEOUT = timedelta(minutes=30)


@dataclass
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    initialized: bool = False
    #: The processes on this node (torchrun's LOCAL_WORLD_SIZE).
    local_world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, device: torch.device) -> "DistContext":
        """Join the process group if torchrun started this process, else a 1-process context."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        rank = int(os.environ["RANK"])
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        local_world = int(os.environ.get("LOCAL_WORLD_SIZE", str(world)))
        if device.type == "cuda":
            torch.cuda.set_device(local_rank)
            backend = "nccl"
        else:
            backend = "gloo"
            torch.set_num_threads(max(1, (os.cpu_count() or 1) // local_world))
        if not dist.is_initialized():
            dist.init_process_group(backend=backend, timeout=TIMEOUT)
        return cls(rank=rank, world_size=world, local_rank=local_rank, initialized=True, local_world_size=local_world)

    def device_for(self, device: torch.device) -> torch.device:
        if device.type == "cuda" and self.initialized:
            return torch.device("cuda", self.local_rank)
        return device

    def barrier(self) -> None:
        if self.initialized:
            dist.barrier()

    def gather(self, obj):
        """Rank 0 gets the list of every rank's ``obj`` (in rank order); others get None."""
        if not self.initialized:
            return [obj]
        out = [None] * self.world_size if self.is_main else None
        dist.gather_object(obj, out, dst=0)
        return out

    def broadcast(self, obj):
        if not self.initialized:
            return obj
        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def close(self) -> None:
        """Leave the process group, every rank together: call it on all ranks after the last
        collective (a barrier, then ``destroy_process_group``). Later calls do nothing."""
        if self.initialized and dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()
        self.initialized = False


def assign_groups(sizes: dict[str, int], world_size: int) -> list[list[str]]:
    """Deterministic balanced split: largest groups first, each to the least-loaded rank, and among
    equally loaded ranks to the last: rank 0 renders the data before the groups and writes every
    result after them, so with an odd count of equal groups it takes one fewer.

    Args:
        sizes: group name -> cost (e.g. its number of training images).
        world_size: the number of processes.

    Returns:
        One sorted list of group names per rank.

    Example:
        >>> assign_groups({"a": 5, "b": 3, "c": 2}, 2)
        [['b', 'c'], ['a']]
        >>> [len(s) for s in assign_groups({g: 300 for g in "abcdefghijk"}, 2)]
        [5, 6]
    """
    if world_size < 1:
        raise ValueError(f"world_size must be >= 1, got {world_size}")
    loads = [0] * world_size
    shares: list[list[str]] = [[] for _ in range(world_size)]
    for name in sorted(sizes, key=lambda g: (-sizes[g], g)):
        r = min(range(world_size), key=lambda i: (loads[i], -i))
        shares[r].append(name)
        loads[r] += sizes[name]
    return [sorted(s) for s in shares]
