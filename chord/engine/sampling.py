"""Seeded sample order: the same (seed, epoch) gives the same batches, resumed or not, on any
number of processes."""

from __future__ import annotations

import math

import torch
from torch.utils.data import Sampler


class EpochShuffle(Sampler[int]):
    """A permutation of ``range(n)`` drawn from ``(seed, epoch)``, split across processes.

    Process ``rank`` of ``world`` takes every ``world``-th index of the permutation, the
    permutation padded by its own start so that every process gets the same count (as
    ``DistributedSampler`` does). Lightning calls :meth:`set_epoch` before each epoch, so a
    run resumed at epoch ``e`` sees exactly the order an uninterrupted run saw.

    Args:
        n: dataset length; seed: the run's seed; rank, world: this process and the process count;
        shuffle: ``False`` keeps the dataset order (validation).
        tag_epoch: yield ``epoch * n + i`` instead of ``i``, for datasets whose random
            augmentations are drawn from ``(seed, epoch, i)`` (see :func:`untag`).
    """

    def __init__(self, n: int, seed: int = 0, rank: int = 0, world: int = 1, shuffle: bool = True,
                 tag_epoch: bool = False):
        if n < 1:
            raise ValueError(f"cannot sample from an empty dataset (n={n})")
        if not 0 <= rank < world:
            raise ValueError(f"rank {rank} is not in [0, {world})")
        self.n, self.seed, self.rank, self.world, self.shuffle = n, int(seed), rank, world, shuffle
        self.tag_epoch = tag_epoch
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return math.ceil(self.n / self.world)

    def __iter__(self):
        if self.shuffle:
            g = torch.Generator().manual_seed((self.seed * 1_000_003 + self.epoch * 7_919 + 17) % (2**63 - 1))
            order = torch.randperm(self.n, generator=g).tolist()
        else:
            order = list(range(self.n))
        total = len(self) * self.world
        order = (order * math.ceil(total / self.n))[:total][self.rank :: self.world]
        if self.tag_epoch:
            order = [self.epoch * self.n + i for i in order]
        return iter(order)


def untag(index: int, n: int) -> tuple[int, int]:
    """``(sample index, epoch)`` of an index :class:`EpochShuffle` yields with ``tag_epoch``."""
    return index % n, index // n
