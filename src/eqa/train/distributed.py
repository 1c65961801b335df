"""Training on several processes or machines under ``torchrun`` (data parallel, as DDP does it).

``torchrun --nproc-per-node N -m eqa train cnn|nav ...`` starts N copies of the trainer; each is
one *rank*. Every rank builds the same model from the same seed and draws the same global batch;
it computes the loss and gradients of its own shard of that batch (``batch[rank::N]``); the
gradients are averaged over the ranks (an all-reduce) before every optimiser step, so all ranks
keep identical weights. Rank 0 alone writes logs and checkpoints; every rank resumes from them.

The averaging is written out (:meth:`Ranks.average_gradients`) rather than done by wrapping the
model in ``DistributedDataParallel``: the navigators' losses call several of their methods
(question encoder, planner, controller), while DDP only synchronises what runs through
``forward``. The result is DDP's: gradients averaged over ranks, BatchNorm statistics of each
rank's own shard, buffers taken from rank 0.

The process group uses gloo: these trainers run on the CPU. Without ``torchrun`` (no
``WORLD_SIZE`` in the environment) everything here is a no-op and nothing is initialised.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch


@dataclass(frozen=True)
class Ranks:
    """This process's place among the ranks of a torchrun job (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        """True on the rank that writes logs and checkpoints."""
        return self.rank == 0

    def shard(self, idx: Any) -> Any:
        """This rank's share of a global batch of indices (every ``world``-th, from ``rank``)."""
        return idx[self.rank :: self.world]

    def average_gradients(self, model: torch.nn.Module) -> None:
        """Average the gradients over the ranks (one flat all-reduce); take rank 0's buffers."""
        if self.world == 1:
            return
        import torch.distributed as dist

        params = [p for p in model.parameters() if p.requires_grad]
        for p in params:
            if p.grad is None:  # unused by this shard's loss: contributes zero
                p.grad = torch.zeros_like(p)
        flat = torch.cat([p.grad.reshape(-1) for p in params])
        dist.all_reduce(flat)
        flat /= self.world
        k = 0
        for p in params:
            n = p.numel()
            p.grad.copy_(flat[k : k + n].view_as(p))
            k += n
        for b in model.buffers():
            dist.broadcast(b, 0)

    def weight(self, shard: int, batch: int) -> float:
        """The factor of a shard's mean loss that makes the ranks' average the batch's mean.

        A shard of ``shard`` of the ``batch`` examples stands for ``shard / batch`` of the global
        mean; the all-reduce divides by ``world``, hence ``shard * world / batch`` (1 for equal
        shards; a short last batch gives some ranks fewer examples).
        """
        return shard * self.world / batch

    def total(self, value: float) -> float:
        """``value`` summed over the ranks (for logging the global batch's numbers)."""
        if self.world == 1:
            return value
        import torch.distributed as dist

        t = torch.tensor([float(value)], dtype=torch.float64)
        dist.all_reduce(t)
        return float(t.item())

    def barrier(self) -> None:
        """Wait for every rank."""
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()

    @contextmanager
    def main_first(self) -> Iterator[None]:
        """Rank 0 runs the body first (filling a cache), the others after it (reading it)."""
        if not self.main:
            self.barrier()
        yield
        if self.main:
            self.barrier()


def ranks() -> Ranks:
    """The ranks of this torchrun job, joining its process group on first use."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return Ranks()
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return Ranks(dist.get_rank(), dist.get_world_size())
