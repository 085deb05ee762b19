"""Grouped bar charts of measured figures (the benchmarks' ``--plot``), written as PNG atomically."""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

from chord.io.atomic import atomic_path

DPI = 100
PANEL_HEIGHT = 3.6
"""Inches of one panel."""
GROUP_WIDTH = 0.9
"""Inches of one group of bars (at least 3.5 inches a panel)."""
MAX_WIDTH = 15.0
"""Inches: panels that would make a wider row go on further rows."""


@dataclass(frozen=True)
class Bars:
    """One panel: per group (x position) one bar of each series, side by side.

    ``labels`` optionally writes a text over bars: ``{series: [text per group]}`` ("" for none);
    ``lines`` draws dashed horizontal reference lines, ``{text: y}`` (e.g. targets). A value that
    is NaN draws no bar (a figure that was not measured).
    """

    groups: list[str]
    series: dict[str, list[float]]
    title: str = ""
    ylabel: str = ""
    log: bool = False
    labels: dict[str, list[str]] = field(default_factory=dict)
    lines: dict[str, float] = field(default_factory=dict)

    def check(self) -> None:
        """Raises ValueError: no groups or series, or a series or labels list whose length is not the groups'."""
        if not self.groups or not self.series:
            raise ValueError(f"bar chart {self.title!r}: needs at least one group and one series")
        for kind, table in (("series", self.series), ("labels", self.labels)):
            for name, values in table.items():
                if len(values) != len(self.groups):
                    raise ValueError(f"bar chart {self.title!r}: {kind} {name!r} has {len(values)} values "
                                     f"for {len(self.groups)} groups")
        if unknown := set(self.labels) - set(self.series):
            raise ValueError(f"bar chart {self.title!r}: labels for series that are not drawn: {sorted(unknown)}")


def panel_width(panel: Bars) -> float:
    """Inches of a panel: :data:`GROUP_WIDTH` a group, at least 3.5."""
    return max(3.5, 1.2 + GROUP_WIDTH * len(panel.groups) * max(1.0, len(panel.series) / 2))


def _draw(ax, panel: Bars, legend: bool) -> None:
    n = len(panel.series)
    width = 0.8 / n
    for i, (name, values) in enumerate(panel.series.items()):
        x = [g + (i - (n - 1) / 2) * width for g in range(len(panel.groups))]
        bars = ax.bar(x, values, width * 0.95, label=name, color=f"C{i}")
        texts = panel.labels.get(name)
        if texts:
            shown = [t if not math.isnan(v) else "" for t, v in zip(texts, values, strict=True)]
            ax.bar_label(bars, labels=shown, fontsize=7, padding=2)
    ax.set_xticks(range(len(panel.groups)), panel.groups, fontsize=8,
                  rotation=30 if max(map(len, panel.groups)) > 8 else 0, ha="right" if max(map(len, panel.groups)) > 8 else "center")
    ax.tick_params(axis="y", labelsize=8)
    for text, y in panel.lines.items():
        ax.axhline(y, color="0.35", ls="--", lw=1.0, zorder=1.5)
        ax.annotate(text, (0, y), xycoords=("axes fraction", "data"), xytext=(3, 2), textcoords="offset points",
                    fontsize=7, color="0.3")
    if panel.log:
        ax.set_yscale("log")
        low = min((v for vs in panel.series.values() for v in vs if v > 0), default=1.0)
        ax.set_ylim(bottom=10 ** math.floor(math.log10(low)))  # bars from a round decade below the lowest
        ax.margins(y=0.15)
    else:
        top = max((v for vs in [*panel.series.values(), panel.lines.values()] for v in vs if not math.isnan(v)),
                  default=1.0)
        if top > 0:
            ax.set_ylim(top=top * 1.15)  # room for the labels over the bars
    ax.set_title(panel.title, fontsize=10)
    ax.set_ylabel(panel.ylabel, fontsize=9)
    ax.grid(axis="y", alpha=0.3, lw=0.5)
    ax.set_axisbelow(True)
    if legend:
        ax.legend(fontsize=8, loc="best")


def bar_charts(panels: list[Bars], path: str | Path, title: str = "") -> Path:
    """Draw the panels side by side into the PNG ``path`` (written atomically; folders made).

    Panels go side by side, on as many rows as keep a row within :data:`MAX_WIDTH` inches (one
    row: :func:`panel_width` inches each; more: all as wide as the widest), :data:`PANEL_HEIGHT`
    high (plus the title,
    wrapped to the width, and one legend line under the panels when they (more than one) all draw the same series),
    at :data:`DPI`.

    Returns:
        ``path``.
    Raises:
        ValueError: no panels, or a panel whose series or labels do not match its groups.
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    if not panels:
        raise ValueError("bar_charts needs at least one panel")
    for p in panels:
        p.check()
    widths = [panel_width(p) for p in panels]
    cols = len(panels)
    while cols > 1 and max(widths) * cols > MAX_WIDTH and sum(widths) > MAX_WIDTH:
        cols -= 1
    rows = -(-len(panels) // cols)
    if rows > 1:
        widths = [max(widths)] * cols
    shared = len(panels) > 1 and len({tuple(p.series) for p in panels}) == 1  # one legend for all
    lines = textwrap.wrap(title, max(20, int(sum(widths) * 10))) if title else []
    fig = Figure(figsize=(sum(widths), PANEL_HEIGHT * rows + 0.25 * len(lines) + 0.3 * shared), dpi=DPI,
                 layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, width_ratios=widths).ravel()
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    for ax, p in zip(axes, panels, strict=False):
        _draw(ax, p, legend=not shared)
    if lines:
        fig.suptitle("\n".join(lines), fontsize=11)
    if shared:
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=len(panels[0].series),
                   fontsize=8, frameon=False)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return Path(path)


def bar_chart(groups: list[str], series: dict[str, list[float]], title: str, ylabel: str, path: str | Path,
              log: bool = False, labels: dict[str, list[str]] | None = None) -> Path:
    """A one-panel grouped bar chart: per group one bar of each series (see :class:`Bars`), as PNG.

    Args:
        groups: the x labels, e.g. the objects. series: ``{name: one value per group}``.
        title, ylabel: the panel's. path: the PNG to write. log: a log y axis.
        labels: optional ``{series: text per group}`` written over the bars.
    Returns:
        ``path``.
    Raises:
        ValueError: no groups or series, or a list whose length is not ``len(groups)``.
    """
    return bar_charts([Bars(list(groups), dict(series), title, ylabel, log, dict(labels or {}))], path)
