"""Data-parallel training on torch.distributed: which rank this process is, and the collectives
the trainer needs (gloo on CPU, NCCL on CUDA). One process without torchrun never imports
torch.distributed: :func:`from_environment` returns the single-process context."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class DistContext:
    """This process's place in the job (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world_size: int = 1
    backend: str = ''

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def share(self, items: list, rank: int | None = None) -> list:
        """This rank's (or ``rank``'s) share of ``items`` (drives): every world_size-th from it."""
        return items[self.rank if rank is None else rank::self.world_size]

    def all_gather_objects(self, obj) -> list:
        """``obj`` of every rank, in rank order (small Python objects: names, paths, counts)."""
        if not self.enabled:
            return [obj]
        import torch.distributed as dist

        out: list = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def any(self, flag: bool) -> bool:
        """True on every rank when it is true on any (ranks must take the same branch)."""
        if not self.enabled:
            return flag
        import torch.distributed as dist

        t = torch.tensor([int(flag)], device=self.device_of_collectives)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item())

    def gather_rows(self, x: Tensor) -> Tensor:
        """Every rank's ``x`` concatenated along dim 0 in rank order (the row counts may differ)."""
        if not self.enabled:
            return x
        import torch.distributed as dist

        dev = self.device_of_collectives
        sizes = [torch.zeros(1, dtype=torch.int64, device=dev) for _ in range(self.world_size)]
        dist.all_gather(sizes, torch.tensor([x.shape[0]], dtype=torch.int64, device=dev))
        n = [int(s.item()) for s in sizes]
        padded = torch.zeros((max(n), *x.shape[1:]), dtype=x.dtype, device=dev)
        padded[:x.shape[0]] = x.to(dev)
        parts = [torch.empty_like(padded) for _ in range(self.world_size)]
        dist.all_gather(parts, padded)
        return torch.cat([p[:k] for p, k in zip(parts, n, strict=True)]).to(x.device)

    def sum(self, value: float) -> float:
        if not self.enabled:
            return value
        import torch.distributed as dist

        t = torch.tensor([float(value)], dtype=torch.float64, device=self.device_of_collectives)
        dist.all_reduce(t)
        return float(t.item())

    @property
    def device_of_collectives(self) -> torch.device:
        """NCCL reduces CUDA tensors only; gloo CPU ones."""
        return torch.device('cuda', torch.cuda.current_device()) if self.backend == 'nccl' else torch.device('cpu')

    def close(self) -> None:
        """Leave the job together: a rank that tore its group down while another still wrote its
        results was seen to abort the other at exit (gloo)."""
        if self.enabled:
            import torch.distributed as dist

            if dist.is_initialized():
                dist.barrier()
                dist.destroy_process_group()


def launched_by_torchrun() -> bool:
    return int(os.environ.get('WORLD_SIZE', '1')) > 1


def from_environment(device: torch.device) -> DistContext:
    """Join the process group that torchrun describes in the environment (RANK, WORLD_SIZE,
    MASTER_ADDR / PORT); the single-process context when not launched by it."""
    if not launched_by_torchrun():
        return DistContext()
    import torch.distributed as dist

    backend = 'nccl' if device.type == 'cuda' else 'gloo'
    if device.type == 'cuda':
        torch.cuda.set_device(int(os.environ.get('LOCAL_RANK', '0')))
    if not dist.is_initialized():
        dist.init_process_group(backend)
    return DistContext(dist.get_rank(), dist.get_world_size(), backend)
