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

from chord.engine.config import TrainConfig, lr_scale

LossFn = Callable[[object, Mapping], Mapping[str, torch.Tensor]]


def step_seed(seed: int, epoch: int, batch: int, rank: int = 0) -> int:
    """The seed of torch's global generator (dropout, noise) in training step ``batch`` of ``epoch`` on process ``rank``."""
    return (int(seed) * 1_000_003 + int(epoch) * 7_919 + int(batch) * 15_485_863 + int(rank) * 104_729 + 31) % (2**63 - 1)


def param_groups(network: nn.Module, lr: float, lrs: Mapping[str, float]) -> list[dict]:
    """The optimiser's parameter groups: one per ``lrs`` entry ``{name prefix: learning rate}`` holding the
    parameters named ``prefix`` or ``prefix.*`` (the first matching prefix wins), then the rest at ``lr``.

    Raises:
        ValueError: a prefix that names no parameter.
    """
    named = list(network.named_parameters())
    taken: set[str] = set()
    groups = []
    for prefix, group_lr in lrs.items():
        params = [p for n, p in named if n not in taken and (n == prefix or n.startswith(prefix + "."))]
        if not params:
            raise ValueError(f"learning rate of {prefix!r}: the network has no parameter {prefix}[.*]")
        taken.update(n for n, _ in named if n == prefix or n.startswith(prefix + "."))
        groups.append({"params": params, "lr": float(group_lr), "name": prefix})
    rest = [p for n, p in named if n not in taken]
    if rest:
        groups.append({"params": rest, "lr": float(lr), "name": "rest"})
    return groups


class TaskModule(pl.LightningModule):
    """Trains ``network`` on ``loss`` with the optimiser and step schedule of ``config``.

    Logs every loss term as ``train/<term>`` (per step and per epoch) and ``val/<term>`` (per
    epoch, synchronised across processes), plus the learning rates. Torch's global generator
    (dropout) is reseeded from ``(seed, epoch, step, rank)`` before every training step
    (:func:`step_seed`), so a resumed run draws what an uninterrupted one drew.

    Args:
        network: the plain network; ``network(batch)`` -> output.
        loss: ``loss(output, batch)`` -> mapping of scalar terms including ``"total"``.
        config: optimiser and schedule (:func:`chord.engine.config.lr_scale` scales every group's rate).
        lrs: learning rates of parameter groups, ``{name prefix: lr}`` (:func:`param_groups`); the
            parameters no prefix names train at ``config.lr``. None: one group at ``config.lr``.
        after_step: called with the network (under ``no_grad``) after every optimiser step, e.g. to
            project parameters back into their domain.
    """

    def __init__(self, network: nn.Module, loss: LossFn, config: TrainConfig, lrs: Mapping[str, float] | None = None,
                 after_step: Callable[[nn.Module], None] | None = None):
        super().__init__()
        self.network = network
        self.loss = loss
        self.config = config
        self.lrs = dict(lrs) if lrs else None
        self.after_step = after_step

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

    def on_train_batch_start(self, batch, batch_idx: int) -> None:
        torch.manual_seed(step_seed(self.config.seed, self.current_epoch, batch_idx, self.global_rank))

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def on_train_batch_end(self, outputs, batch, batch_idx: int) -> None:
        if self.after_step is not None:
            with torch.no_grad():
                self.after_step(self.network)

    def validation_step(self, batch, batch_idx: int) -> None:
        self._step(batch, "val")

    def configure_optimizers(self):
        c = self.config
        cls = torch.optim.AdamW if c.optimizer == "adamw" else torch.optim.Adam
        params = param_groups(self.network, c.lr, self.lrs) if self.lrs else self.network.parameters()
        optimizer = cls(params, lr=c.lr, weight_decay=c.weight_decay)
        schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: lr_scale(c, epoch))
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
