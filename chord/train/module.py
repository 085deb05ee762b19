"""The LightningModule that trains any of chord's plain networks.

A network is a plain ``nn.Module`` whose ``forward(batch)`` returns its output; its loss
is a separate function ``loss(output, batch) -> {"total": tensor, other terms...}``. The
network never sees the engine: :class:`TaskModule` owns the optimiser, the schedule and the
logging, and Lightning moves the batches to the device.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import pytorch_lightning as pl
import torch
from torch import nn

from chord.train.config import TrainConfig

LossFn = Callable[[object, Mapping], Mapping[str, torch.Tensor]]


class TaskModule(pl.LightningModule):
    """Trains ``network`` on ``loss`` with the optimiser and step schedule of ``config``.

    Logs every loss term as ``train/<term>`` (per step and per epoch) and ``val/<term>`` (per
    epoch, synchronised across processes), plus the learning rate.

    Args:
        network: the plain network; ``network(batch)`` -> output.
        loss: ``loss(output, batch)`` -> mapping of scalar terms including ``"total"``.
        config: optimiser and schedule.
    """

    def __init__(self, network: nn.Module, loss: LossFn, config: TrainConfig):
        super().__init__()
        self.network = network
        self.loss = loss
        self.config = config

    def forward(self, batch):
        return self.network(batch)

    def _step(self, batch, stage: str) -> torch.Tensor:
        terms = self.loss(self.network(batch), batch)
        if "total" not in terms:
            raise KeyError(f"the loss returned {sorted(terms)}; it must include 'total'")
        size = _batch_size(batch)
        on_step = stage == "train"
        for name, value in terms.items():
            self.log(f"{stage}/{name}", value.detach(), on_step=on_step, on_epoch=True, batch_size=size,
                     sync_dist=not on_step, prog_bar=name == "total")
        return terms["total"]

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch, batch_idx: int) -> None:
        self._step(batch, "val")

    def configure_optimizers(self):
        c = self.config
        cls = torch.optim.AdamW if c.optimizer == "adamw" else torch.optim.Adam
        optimizer = cls(self.network.parameters(), lr=c.lr, weight_decay=c.weight_decay)
        schedule = torch.optim.lr_scheduler.MultiStepLR(optimizer, milestones=list(c.lr_milestones), gamma=c.lr_factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "epoch"}}


def _batch_size(batch) -> int:
    """The leading dimension of the first tensor in a (nested) batch."""
    if isinstance(batch, torch.Tensor):
        return len(batch)
    values = batch.values() if isinstance(batch, Mapping) else batch
    for v in values:
        if isinstance(v, (torch.Tensor, Mapping, list, tuple)):
            try:
                return _batch_size(v)
            except ValueError:
                continue
    raise ValueError("the batch holds no tensor")
