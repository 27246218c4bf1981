"""PNG plots of the offline evaluation, laid out like the paper's Fig. 7, Table 1, Fig. 9, Fig. 10.

Plain functions of already-aggregated numbers (no result files read here); each writes one PNG
with the object-oriented matplotlib API (no pyplot state, no display needed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

STRATEGY_STYLE = {"S1": ("tab:blue", "o"), "S2": ("tab:orange", "s"), "S3": ("tab:green", "^")}
DPI = 100


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", dpi=DPI)
    return path


def _radial_floor(values: np.ndarray) -> float:
    """Inner radius of a radial plot: 0, or a tenth below the smallest value when that is high."""
    finite = values[np.isfinite(values)]
    if finite.size == 0 or finite.min() < 0.5:
        return 0.0
    return float(np.floor(finite.min() * 10.0) / 10.0 - 0.1)


def _values(by_strategy: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.concatenate([np.asarray(v, float) for v in by_strategy.values()] or [[0.0]])


def plot_radial(
    path: Path,
    objects: Sequence[str],
    panels: Sequence[tuple[str, Mapping[str, np.ndarray]]],
) -> Path:
    """Fig. 7 (top): per-object F-score on polar axes; a panel per detector, a line per strategy."""
    n = len(panels)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig = Figure(figsize=(4.6 * cols, 4.4 * rows), layout="constrained")
    angles = np.linspace(0.0, 2.0 * np.pi, len(objects), endpoint=False)
    closed = np.append(angles, angles[:1])
    floors = [_radial_floor(_values(by)) for _, by in panels]
    common = min([f for f in floors if f > 0], default=0.0)  # one scale for comparable panels
    for i, (title, by_strategy) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, i + 1, projection="polar")
        floor = common if floors[i] > 0 else 0.0
        for strategy, v in by_strategy.items():
            color, marker = STRATEGY_STYLE.get(strategy, ("k", "."))
            v = np.asarray(v, float)
            ax.plot(closed, np.append(v, v[:1]), color=color, marker=marker, label=strategy)
        ax.set_ylim(floor, 1.0)
        ax.set_xticks(angles, [o.replace("_", "\n") for o in objects], fontsize=8)
        ax.set_title(f"{title}  (r from {floor:.1f})", fontsize=10)
        ax.tick_params(axis="y", labelsize=7)
        if i == 0:
            ax.legend(loc="upper right", bbox_to_anchor=(1.25, 1.12), fontsize=8)
    return _save(fig, path)


def plot_grouped_bars(
    path: Path,
    labels: Sequence[str],
    groups: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str,
    ylabel: str = "F-score (slip)",
) -> Path:
    """Fig. 7 (bottom) / Fig. 9: mean +- std bars per label, one bar colour per group."""
    fig = Figure(
        figsize=(max(6.0, 1.1 * len(labels) * max(1, len(groups))), 4.2), layout="constrained"
    )
    ax = fig.add_subplot()
    x = np.arange(len(labels))
    width = 0.8 / max(1, len(groups))
    for k, (name, (mean, std)) in enumerate(groups.items()):
        pos = x - 0.4 + width * (k + 0.5)
        bars = ax.bar(pos, mean, width, yerr=np.nan_to_num(std), capsize=3, label=name)
        for bar, m in zip(bars, mean, strict=True):
            if np.isfinite(m):
                ax.text(
                    bar.get_x() + bar.get_width() / 2,
                    0.02,
                    f"{m:.2f}",
                    ha="center",
                    va="bottom",
                    fontsize=7,
                    rotation=90,
                    color="white",
                )
    ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=9)
    ax.set_ylim(0.0, 1.15)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right", ncols=len(groups))
    return _save(fig, path)


def _heatmap(ax, matrix: np.ndarray, rows: Sequence[str], cols: Sequence[str], title: str) -> None:
    ax.imshow(matrix, vmin=0.0, vmax=1.0, cmap="viridis", aspect="auto")
    ax.set_xticks(np.arange(len(cols)), cols)
    ax.set_yticks(np.arange(len(rows)), rows)
    for (i, j), v in np.ndenumerate(matrix):
        text = "-" if not np.isfinite(v) else f"{v:.2f}"
        ax.text(
            j,
            i,
            text,
            ha="center",
            va="center",
            fontsize=8,
            color="black" if np.isfinite(v) and v > 0.6 else "white",
        )
    ax.set_title(title, fontsize=10)


def plot_channel_heatmaps(
    path: Path,
    cols: Sequence[str],
    ours: tuple[Sequence[str], np.ndarray],
    paper: tuple[Sequence[str], np.ndarray],
) -> Path:
    """Table 1 as two heatmaps, this run beside the paper's values (same colour scale)."""
    fig = Figure(
        figsize=(11.0, 0.45 * max(len(ours[0]), len(paper[0])) + 1.8), layout="constrained"
    )
    ax_ours, ax_paper = fig.subplots(1, 2)
    _heatmap(ax_ours, ours[1], ours[0], cols, "this run (forest, S2)")
    _heatmap(ax_paper, paper[1], paper[0], cols, "paper, Table 1")
    return _save(fig, path)


def plot_horizons(
    path: Path,
    taus: Sequence[int],
    tau_labels: Sequence[str],
    panels: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
) -> Path:
    """Fig. 10: mean +- std F-score over objects against the horizon, a line per feature."""
    fig = Figure(figsize=(6.4 * len(panels), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    x = np.asarray(taus, float)
    for ax, (title, lines) in zip(axes, panels.items(), strict=True):
        n = max(1, len(lines))
        for k, (feature, (mean, std)) in enumerate(lines.items()):
            shift = (k - (n - 1) / 2) * 0.25  # keep error bars apart
            ax.errorbar(
                x + shift, mean, yerr=np.nan_to_num(std), marker="o", capsize=3, label=feature
            )
        ax.set_xticks(x, tau_labels, fontsize=8)
        ax.set_xlabel("horizon tau_f (frames / ms at 100 Hz)")
        ax.set_ylabel("F-score (slip)")
        low = [np.nanmin(m - np.nan_to_num(s)) for m, s in lines.values() if np.isfinite(m).any()]
        ax.set_ylim(max(0.0, np.floor(10 * min(low, default=0.0)) / 10 - 0.05), 1.0)
        ax.grid(alpha=0.3)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8, loc="lower left")
    return _save(fig, path)
