"""The data module: any map-style datasets, batched with a seeded, process-aware order."""

from __future__ import annotations

from collections.abc import Callable

import pytorch_lightning as pl
from torch.utils.data import DataLoader, Dataset

from chord.engine.config import TrainConfig
from chord.engine.sampling import EpochShuffle


class DataModule(pl.LightningDataModule):
    """Training and (optional) validation datasets for the engine.

    The training order is :class:`EpochShuffle` of ``(config.seed, epoch)`` split across the
    run's processes; validation keeps its order. Batches are ``config.batch_size`` per process.

    Args:
        train: the training dataset; val: the validation dataset or None.
        config: batch size, workers and seed; collate: the DataLoader's collate function.
        tag_epoch: the training dataset takes epoch-tagged indices (``EpochShuffle(tag_epoch=True)``):
            its augmentations are drawn from ``(seed, epoch, index)``.
        drop_last: the training epochs leave out their last batch when it is smaller than the others.
    """

    def __init__(self, train: Dataset, val: Dataset | None, config: TrainConfig, collate: Callable | None = None,
                 tag_epoch: bool = False, drop_last: bool = False):
        super().__init__()
        self.train_set, self.val_set, self.config, self.collate = train, val, config, collate
        self.tag_epoch, self.drop_last = tag_epoch, drop_last

    def _loader(self, dataset: Dataset, shuffle: bool) -> DataLoader:
        trainer = self.trainer
        rank, world = (trainer.global_rank, trainer.world_size) if trainer is not None else (0, 1)
        sampler = EpochShuffle(len(dataset), self.config.seed, rank, world, shuffle=shuffle,
                               tag_epoch=shuffle and self.tag_epoch)
        workers = self.config.num_workers
        return DataLoader(dataset, batch_size=self.config.batch_size, sampler=sampler, num_workers=workers,
                          collate_fn=self.collate, persistent_workers=workers > 0, drop_last=shuffle and self.drop_last)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader | list:
        return self._loader(self.val_set, shuffle=False) if self.val_set is not None else []
