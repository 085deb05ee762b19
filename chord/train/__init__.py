"""The training engine (PyTorch Lightning) every network of chord trains on.

>>> from chord.train import DataModule, TaskModule, TrainConfig, fit
>>> result = fit(lambda: TaskModule(network, loss, config.train), DataModule(train, val, config.train), config, "runs/x")

Networks stay plain ``nn.Module``s (``forward(batch)``), losses plain functions; see
:mod:`chord.train.engine` for the run folder, resume, determinism and multi-GPU / SLURM use.
"""

from chord.train.config import TrainConfig
from chord.train.datamodule import DataModule
from chord.train.engine import FitResult, fit
from chord.train.module import TaskModule

__all__ = ["DataModule", "FitResult", "TaskModule", "TrainConfig", "fit"]
