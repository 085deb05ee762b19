"""Training curves: ``RUN/logs/curves.png`` drawn from a run's CSV logs, during and after training.

A run's CSV logs are ``RUN/logs/version_K/metrics.csv``, one folder per start of the run
(a resumed run adds ``version_K+1``); :func:`read_metrics` joins them in order of ``K`` and
:func:`plot_training_curves` draws one panel per loss (``train/X_step`` as a thin line with a
smoothed line over it, ``train/X_epoch`` and ``val/X`` as markers at the epochs' last steps,
against the global step, the epochs on the top axis) and the learning rate in a small panel
below. :class:`TrainingCurves` is the Lightning callback the engine uses to redraw it.

It lives in the engine's layer, not in ``chord.viz``, because the training engine draws it and
``chord.layers`` lets ``engine`` import only the layers below it.
"""

from __future__ import annotations

import csv
import logging
import math
import re
import time
from pathlib import Path

import numpy as np
from pytorch_lightning.callbacks import Callback

from chord.io.atomic import atomic_path

log = logging.getLogger(__name__)

CURVES_FILE = "curves.png"
DPI = 100
PANEL_SIZE = (4.8, 3.1)
"""Inches (width, height) of one loss panel."""
LR_HEIGHT = 1.6
"""Inches of the learning-rate panel (as wide as the figure)."""
COLUMNS = 3
"""Loss panels per row at most."""
HEADER = 0.6
"""Inches above the panels (the figure's title, the legend under it)."""
MARGINS = (0.8, 0.2, 0.5)
"""Inches inside a panel's cell left, right and below its axes (tick labels, axis labels)."""
TOP, TOP_FIRST = 0.35, 0.85
"""Inches of a cell above its axes (its title; in the first row also the epoch axis)."""
LOG_SPAN = 20.0
"""A panel gets a log y axis when its positive values span more than this factor."""

Series = tuple[np.ndarray, np.ndarray]
"""(steps (N,) int, values (N,) float) of one logged metric, in logging order."""


def _version(path: Path) -> int:
    match = re.fullmatch(r"version_(\d+)", path.parent.name)
    return int(match.group(1)) if match else -1


def read_metrics(run_dir: str | Path) -> tuple[dict[str, Series], dict[int, int]]:
    """Every metric of a run's CSV logs, the starts of a resumed run joined in order.

    Rows of an earlier start at or after the first step of a later one (steps that the later
    start ran again after resuming from an older checkpoint) are dropped.

    Args:
        run_dir: the run folder (holding ``logs/version_K/metrics.csv``).
    Returns:
        (metrics, epoch_ends): ``{column: (steps, values)}`` for every column but ``epoch`` and
        ``step`` (empty cells skipped), and ``{epoch: its last logged step}``.
    Raises:
        ValueError: the run has no ``logs/version_K/metrics.csv`` with a row in it.
    """
    logs = Path(run_dir) / "logs"
    files = sorted((p for p in logs.glob("version_*/metrics.csv") if _version(p) >= 0), key=_version)
    starts = []
    for path in files:
        with path.open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("step")]
        if rows:
            starts.append(rows)
    if not starts:
        raise ValueError(f"{run_dir} has no training logs (no rows in {logs}/version_K/metrics.csv)")
    kept = []
    for i, rows in enumerate(starts):
        later = [int(r["step"]) for s in starts[i + 1 :] for r in s]
        limit = min(later) if later else math.inf
        kept += [r for r in rows if int(r["step"]) < limit]
    columns: dict[str, tuple[list[int], list[float]]] = {}
    epoch_ends: dict[int, int] = {}
    for r in kept:
        step = int(r["step"])
        if r.get("epoch"):
            e = int(float(r["epoch"]))
            epoch_ends[e] = max(epoch_ends.get(e, step), step)
        for key, value in r.items():
            if key in ("epoch", "step") or key is None or value in ("", None):
                continue
            steps, values = columns.setdefault(key, ([], []))
            steps.append(step)
            values.append(float(value))
    metrics = {k: (np.asarray(s, np.int64), np.asarray(v, np.float64)) for k, (s, v) in columns.items()}
    return metrics, epoch_ends


def loss_groups(columns: list[str]) -> dict[str, dict[str, str]]:
    """Group the logged columns by loss: ``{"depth": {"step": "train/depth_step", "epoch":
    "train/depth_epoch", "val": "val/depth"}, ...}`` (``total`` first, then by name); the
    learning rates (``lr-*``) are left out. A column of another form is a group of its own (``"other"``)."""
    groups: dict[str, dict[str, str]] = {}
    for c in columns:
        if c.startswith("lr-"):
            continue
        if m := re.fullmatch(r"train/(.+)_(step|epoch)", c):
            groups.setdefault(m.group(1), {})[m.group(2)] = c
        elif m := re.fullmatch(r"val/(.+)", c):
            groups.setdefault(m.group(1), {})["val"] = c
        else:
            groups.setdefault(c, {})["other"] = c
    return dict(sorted(groups.items(), key=lambda kv: (kv[0] != "total", kv[0])))


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average over ``window`` samples (made odd), the ends averaged over the samples
    there are (no lag, no pull towards 0): (N,) -> (N,)."""
    values = np.asarray(values, np.float64)
    if not len(values):
        return values.copy()
    half = max(0, min(int(window) // 2, (len(values) - 1) // 2))  # np.convolve "same" keeps the longer length
    kernel = np.ones(2 * half + 1)
    return np.convolve(values, kernel, "same") / np.convolve(np.ones_like(values), kernel, "same")


def _log_y(ax, values: list[np.ndarray]) -> None:
    v = np.concatenate(values) if values else np.zeros(0)
    v = v[np.isfinite(v)]
    if len(v) and (v > 0).all() and v.max() / v.min() > LOG_SPAN:
        ax.set_yscale("log")


def _interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """np.interp, extended linearly past both ends (an axis transform must not clamp)."""
    y = np.interp(x, xp, fp)
    lo, hi = (fp[1] - fp[0]) / (xp[1] - xp[0]), (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    y = np.where(x < xp[0], fp[0] + (x - xp[0]) * lo, y)
    return np.where(x > xp[-1], fp[-1] + (x - xp[-1]) * hi, y)


def _epoch_axis(ax, epoch_ends: dict[int, int]) -> None:
    """Epochs along the top of a step axis (epoch e ends at its last step: e + 1 there)."""
    if len(epoch_ends) < 2:
        return
    ends = sorted(epoch_ends.items())
    steps = np.array([0.0] + [s for _, s in ends], float)
    epochs = np.array([0.0] + [e + 1.0 for e, _ in ends], float)
    if (np.diff(steps) <= 0).any() or (np.diff(epochs) <= 0).any():
        return
    top = ax.secondary_xaxis("top", functions=(lambda s: _interp(np.asarray(s, float), steps, epochs),
                                               lambda e: _interp(np.asarray(e, float), epochs, steps)))
    top.set_xlabel("epoch", fontsize=8, labelpad=2)
    top.tick_params(labelsize=7, pad=1)


def _style(ax, title: str, ylabel: str, last: int) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("step", fontsize=8, labelpad=1)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3, lw=0.5)
    ax.grid(alpha=0.1, which="minor", lw=0.5)
    ax.set_xlim(0, max(last, 1))


def _grid(n_groups: int) -> tuple[int, int]:
    """(columns, rows) of the loss panels: at most :data:`COLUMNS` a row, rows as full as they can be."""
    rows = max(1, -(-n_groups // COLUMNS))
    return max(1, -(-n_groups // rows)), rows


def figure_size(n_groups: int, has_lr: bool) -> tuple[int, int]:
    """(width, height) in pixels of :func:`plot_training_curves`' PNG for ``n_groups`` loss panels."""
    cols, rows = _grid(n_groups)
    return (round(PANEL_SIZE[0] * cols * DPI), round((HEADER + rows * PANEL_SIZE[1] + has_lr * LR_HEIGHT) * DPI))


def _rect(fig_size: tuple[float, float], x: float, y: float, w: float, h: float, top: float) -> list[float]:
    """Figure-fraction rectangle of an axes in a cell at (x, y) inches from the top left, w x h inches,
    with :data:`MARGINS` (``top`` inches above)."""
    left, right, bottom = MARGINS
    W, H = fig_size
    return [(x + left) / W, (H - y - h + bottom) / H, (w - left - right) / W, (h - top - bottom) / H]


def plot_training_curves(run_dir: str | Path, path: str | Path | None = None) -> Path:
    """Draw the training curves of a run into ``path`` (default ``RUN/logs/curves.png``), atomically.

    One panel per loss group of :func:`loss_groups` (up to :data:`COLUMNS` a row, each
    :data:`PANEL_SIZE` inches at :data:`DPI`; the epochs on the top axis of the first row),
    then the learning rates against the step in a panel :data:`LR_HEIGHT` inches high (when
    logged): :func:`figure_size` pixels. A panel's y axis is logarithmic when its values span
    more than :data:`LOG_SPAN`. The layout is fixed (no tight layout: drawing stays about a second).

    Returns:
        The PNG's path.
    Raises:
        ValueError: the run has no CSV logs (see :func:`read_metrics`).
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    run_dir = Path(run_dir)
    path = run_dir / "logs" / CURVES_FILE if path is None else Path(path)
    metrics, epoch_ends = read_metrics(run_dir)
    groups = loss_groups(list(metrics))
    lrs = sorted(k for k in metrics if k.startswith("lr-"))
    cols, rows = _grid(len(groups))
    width, height = figure_size(len(groups), bool(lrs))
    size = (width / DPI, height / DPI)
    fig = Figure(figsize=size, dpi=DPI)
    last = max(int(s.max()) for s, _ in metrics.values())
    name = "/".join(run_dir.resolve().parts[-2:])
    fig.suptitle(f"{name}: {len(epoch_ends)} epochs, {last} steps", fontsize=11, y=1 - 0.08 / size[1], va="top")
    pw, ph = PANEL_SIZE
    handles: dict = {}  # one legend for the figure: every loss panel draws the same three kinds
    for i, (group, cols_of) in enumerate(groups.items()):
        r, c = divmod(i, cols)
        top = TOP_FIRST if r == 0 else TOP
        ax = fig.add_axes(_rect(size, c * pw, HEADER + r * ph, pw, ph, top))
        shown = []
        if "step" in cols_of:
            s, v = metrics[cols_of["step"]]
            ax.plot(s, v, color="C0", lw=0.6, alpha=0.35)
            ax.plot(s, smooth(v, max(5, len(v) // 20)), color="C0", lw=1.6, label="train (smoothed)")
            shown.append(v)
        for kind, style in (("epoch", dict(color="C1", marker="o", label="train, epoch mean")),
                            ("val", dict(color="C3", marker="s", label="val")),
                            ("other", dict(color="C2", marker=".", label=group))):
            if kind in cols_of:
                s, v = metrics[cols_of[kind]]
                ax.plot(s, v, ms=4, lw=1.0, **style)
                shown.append(v)
        _log_y(ax, shown)
        _style(ax, group, "loss" if "other" not in cols_of else group, last)
        if "other" in cols_of:
            ax.legend(fontsize=7, loc="best")
        for h in ax.get_lines():
            if not h.get_label().startswith("_") and "other" not in cols_of:
                handles.setdefault(h.get_label(), h)
        if r == 0:
            _epoch_axis(ax, epoch_ends)
    if lrs:
        ax = fig.add_axes(_rect(size, 0, HEADER + rows * ph, size[0], LR_HEIGHT, TOP))
        for k in lrs:
            s, v = metrics[k]
            ax.plot(np.append(s, last), np.append(v, v[-1]), drawstyle="steps-post", lw=1.4, label=k[3:])
        _log_y(ax, [metrics[k][1] for k in lrs])
        _style(ax, "learning rate", f"lr ({lrs[0][3:]})" if len(lrs) == 1 else "lr", last)
        if len(lrs) > 1:
            ax.legend(fontsize=7, loc="best")
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper center", ncols=len(handles), fontsize=8,
                   frameon=False, bbox_to_anchor=(0.5, 1 - 0.3 / size[1]))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return path


class TrainingCurves(Callback):
    """Redraws ``RUN/logs/curves.png`` during training and at its end, on global rank 0 only.

    At the start of every epoch after the first of this start (the previous epoch's train and
    validation values are logged by then), at most every ``min_interval_s`` seconds and at most
    ``1 / BUDGET`` of the time (a draw costing 1 s waits 20 s before the next), and always when
    the fit ends or stops with an exception. The CSV loggers are flushed first. It never fails
    the training: an error is logged as a warning.
    """

    BUDGET = 0.05
    """The largest share of the training time spent drawing during the epochs."""

    def __init__(self, run_dir: str | Path, min_interval_s: float = 30.0):
        self.run_dir, self.min_interval_s = Path(run_dir), min_interval_s
        self._next = -math.inf
        self._epoch_done = False

    def draw(self, trainer, force: bool = False) -> Path | None:
        """Flush the CSV logs and draw the curves (unless it is too early and not ``force``);
        returns the PNG, or None when nothing was drawn."""
        if not trainer.is_global_zero or (not force and time.monotonic() < self._next):
            return None
        start = time.monotonic()
        try:
            from pytorch_lightning.loggers import CSVLogger

            for logger in trainer.loggers:
                if isinstance(logger, CSVLogger):
                    logger.save()
            return plot_training_curves(self.run_dir)
        except Exception as e:  # a picture must never stop a training run
            log.warning(f"training curves of {self.run_dir} not drawn: {type(e).__name__}: {e}")
            return None
        finally:
            now = time.monotonic()
            self._next = now + max(self.min_interval_s, (now - start) / self.BUDGET)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self._epoch_done = True

    def on_train_epoch_start(self, trainer, pl_module) -> None:
        if self._epoch_done:
            self.draw(trainer)

    def on_fit_end(self, trainer, pl_module) -> None:
        self.draw(trainer, force=True)

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        self.draw(trainer, force=True)
