"""The task wiring of the networks the image pipeline runs: the preceding model, the 2D hand
estimator, IKNet, G_N and G_S, each trained on the engine of :mod:`chord.engine` (re-exported here).

>>> from chord.train import DataModule, TaskModule, TrainConfig, fit
>>> result = fit(lambda: TaskModule(network, loss, config.train), DataModule(train, val, config.train), config, "runs/x")
"""

from chord.engine import DataModule, FitResult, TaskModule, TrainConfig, fit

__all__ = ["DataModule", "FitResult", "TaskModule", "TrainConfig", "fit"]
