"""The training engine (PyTorch Lightning) every network of chord trains on: the preceding
model, IKNet, G_N and G_S (:mod:`chord.train`) and the DeepSDF / DIT priors (:mod:`chord.prior`).

>>> from chord.engine import DataModule, TaskModule, TrainConfig, fit
>>> result = fit(lambda: TaskModule(network, loss, config.train), DataModule(train, val, config.train), config, "runs/x")

Networks stay plain ``nn.Module``s (``forward(batch)``), losses plain functions; see
:mod:`chord.engine.trainer` for the run folder, resume, determinism and multi-GPU / SLURM use.
It lies below ``chord.prior`` in :data:`chord.layers.LAYERS` so that every trained network,
the priors included, trains on it.
"""

from chord.engine.config import TrainConfig
from chord.engine.datamodule import DataModule
from chord.engine.module import TaskModule
from chord.engine.trainer import EpochLog, FitResult, fit

__all__ = ["DataModule", "EpochLog", "FitResult", "TaskModule", "TrainConfig", "fit"]
