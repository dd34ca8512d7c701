"""Figures of evaluation and training results, written as PNG files.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas, never through
``pyplot``, so no figure or state outlives a call. Each PNG is written atomically
(:func:`transrl_sumo.io.atomic_path`). Data hold TTT in veh·s; figures show veh·h.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from matplotlib import rcParams
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from transrl_sumo.evaluation.metrics import SECONDS_PER_HOUR, paired_column, split_groups
from transrl_sumo.io import atomic_path


@dataclass(frozen=True)
class PlotStyle:
    """Size and resolution of the figures.

    Attributes:
        dpi: dots per inch of the PNG.
        width_in: width of a one-panel figure, inches.
        height_in: height of one panel row, inches.
        max_columns: panels per row when a figure has one panel per group.
        rolling_window: episodes in the rolling mean of training curves.
    """

    dpi: int = 120
    width_in: float = 8.0
    height_in: float = 4.5
    max_columns: int = 3
    rolling_window: int = 20


DEFAULT_PLOT_STYLE = PlotStyle()
#: Dash patterns cycled once the 10 default colours repeat (plots with many policies).
LINE_STYLES = ("-", "--", ":", "-.")


def _new_figure(width_in: float, height_in: float) -> Figure:
    figure = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_png(figure: Figure, path: Path | str, dpi: int) -> Path:
    """Save ``figure`` as PNG at ``path`` atomically (same-directory temp file)."""
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        figure.savefig(tmp, format="png", dpi=dpi)
    return path


def _ordered_unique(values: pd.Series) -> list:
    return list(dict.fromkeys(values.tolist()))


def plot_ttt_distribution(episodes: pd.DataFrame, path: Path | str, title: str,
                          group_by: list[str] | None = None,
                          style: PlotStyle = DEFAULT_PLOT_STYLE) -> Path:
    """Box plot of episode TTT (veh·h) per policy; one panel per group if ``group_by``.

    Args:
        episodes: one row per episode with ``policy`` and ``ttt`` (veh·s).
        path: PNG file to write.
        title: figure title.
        group_by: columns identifying experiment groups (e.g. ``["beta"]``), or ``None``.
        style: figure size and resolution.

    Returns:
        ``path``. Boxes show quartiles and 1.5 IQR whiskers; the triangle is the mean.
    """
    group_cols = list(group_by or [])
    missing = [col for col in ("policy", "ttt", *group_cols) if col not in episodes.columns]
    if missing:
        raise ValueError(f"episodes lack columns {missing}")
    if episodes.empty:
        raise ValueError("episodes is empty")
    groups = split_groups(episodes, group_cols)

    figure, axes = _panel_grid(len(groups), style)
    for index, (key, group) in enumerate(groups):
        ax = axes[index]
        policies = _ordered_unique(group["policy"])
        data = [
            group.loc[group["policy"] == policy, "ttt"].to_numpy(dtype=float) / SECONDS_PER_HOUR
            for policy in policies
        ]
        ax.boxplot(data, tick_labels=[str(p) for p in policies], showmeans=True)
        ax.set_ylabel("TTT (veh·h)")
        ax.set_xlabel("Policy (box: quartiles, ▲: mean)")
        ax.grid(axis="y", alpha=0.3)
        if len(policies) > 4:  # slanted, anchored at the tick: long names do not collide
            for label in ax.get_xticklabels():
                label.set(rotation=40, ha="right", rotation_mode="anchor")
        if group_cols:
            ax.set_title(", ".join(
                f"{col} = {value}" for col, value in zip(group_cols, key, strict=True)))
    figure.suptitle(title)
    return save_png(figure, path, style.dpi)


def plot_training_curves(curves: Mapping[str, pd.DataFrame], path: Path | str, title: str,
                         style: PlotStyle = DEFAULT_PLOT_STYLE) -> Path:
    """Training curves, one colour per run: per training episode the TTT in excess of UE on
    the same demand seed (if any run has ``ue_ttt``), the raw TTT and the return, each with
    its trailing moving average.

    The random demand of each episode dominates its raw TTT; the excess over same-seed UE,
    ``(ttt - ue_ttt) / 3600`` veh·h, removes most of it, so learning shows in the top panel
    (:mod:`transrl_sumo.evaluation.curves`).

    Args:
        curves: run name -> DataFrame with ``episode``, ``ttt`` (veh·s) and optionally
            ``ue_ttt`` (veh·s) and ``return``; panels: the excess if any run has ``ue_ttt``,
            TTT, and the return if any run has ``return``.
        path: PNG file to write.
        title: figure title.
        style: size, resolution and ``rolling_window`` (episodes, trailing mean; fewer at the
            start).

    Returns:
        ``path``. Raw values are drawn faint, the moving average solid.
    """
    if not curves:
        raise ValueError("no training curves given")
    for name, curve in curves.items():
        missing = [col for col in ("episode", "ttt") if col not in curve.columns]
        if missing:
            raise ValueError(f"training curve {name!r} lacks columns {missing}")
    with_excess = any("ue_ttt" in curve.columns for curve in curves.values())
    with_return = any("return" in curve.columns for curve in curves.values())
    shown = [*(["excess"] if with_excess else []), "ttt", *(["return"] if with_return else [])]
    panels = len(shown)
    wide = 1.6 if len(curves) > 4 else 1.0  # room for the legend beside the panels
    figure = _new_figure(style.width_in * wide, style.height_in * (1 + 0.6 * (panels - 1)))
    axes = dict(zip(shown, figure.subplots(panels, 1, sharex=True, squeeze=False)[:, 0],
                    strict=True))
    window = f"{style.rolling_window}-episode trailing mean"
    for index, (name, curve) in enumerate(curves.items()):
        color = f"C{index % 10}"
        dash = LINE_STYLES[(index // 10) % len(LINE_STYLES)]  # colours repeat: change the dash
        ordered = curve.sort_values("episode")
        series = {"ttt": ordered["ttt"].astype(float) / SECONDS_PER_HOUR}
        if with_excess and "ue_ttt" in ordered.columns:
            series["excess"] = (ordered["ttt"].astype(float)
                                - ordered["ue_ttt"].astype(float)) / SECONDS_PER_HOUR
        if with_return and "return" in ordered.columns:
            series["return"] = ordered["return"].astype(float)
        labelled = False
        for panel in shown:
            if panel not in series:
                continue
            values, ax = series[panel], axes[panel]
            rolling = values.rolling(style.rolling_window, min_periods=1).mean()
            ax.plot(ordered["episode"], values, color=color, alpha=0.25, linewidth=0.8)
            ax.plot(ordered["episode"], rolling, color=color, linewidth=1.8, linestyle=dash,
                    label=None if labelled else str(name))
            labelled = True
    if with_excess:
        axes["excess"].axhline(0.0, color="0.4", linewidth=1.0)
        axes["excess"].set_ylabel("TTT − TTT(UE, same seed)\n(veh·h)")
    axes["ttt"].set_ylabel("TTT (veh·h)")
    if with_return:
        axes["return"].set_ylabel("Episode return\n(vehicles / N)")
    list(axes.values())[-1].set_xlabel("Training episode (index)")
    handles, labels = [], []
    for ax in axes.values():
        ax.grid(alpha=0.3)
        more = ax.get_legend_handles_labels()
        handles += more[0]
        labels += more[1]
    # beside the panels, not over the curves (a study has a dozen of them), clear of the title
    figure.legend(handles, labels, loc="outside right center", fontsize="small")
    figure.suptitle(f"{title}\nsolid: {window}; faint: per episode")
    return save_png(figure, path, style.dpi)


def _panel_grid(panels: int, style: PlotStyle) -> tuple[Figure, list[Any]]:
    """A figure with ``panels`` axes, at most ``style.max_columns`` per row, in reading order
    (the unused cells of the last row are hidden)."""
    columns = min(panels, style.max_columns)
    rows = math.ceil(panels / columns)
    width = style.width_in if columns == 1 else style.width_in * 0.6 * columns
    figure = _new_figure(width, style.height_in * rows)
    axes = list(figure.subplots(rows, columns, squeeze=False).ravel())
    for unused in axes[panels:]:
        unused.set_visible(False)
    return figure, axes[:panels]


def plot_policy_evolution(ratios: Mapping[str, npt.ArrayLike], path: Path | str, title: str,
                          interval_s: float, start_min: float = 0.0,
                          style: PlotStyle = DEFAULT_PLOT_STYLE) -> Path:
    """Share of the flow sent on the first path in each control interval, as step lines.

    Args:
        ratios: policy name (e.g. TransRL, SAC, pre-DSO, DSO) -> array ``(intervals,)`` of
            shares in [0, 1]; value ``k`` holds during ``[k, k + 1) * interval_s``.
        path: PNG file to write.
        title: figure title.
        interval_s: length of a control interval, s (the scenario's ``timing.interval``).
        start_min: time of day at the start of interval 0, minutes (0 = simulation start).
        style: figure size and resolution.

    Returns:
        ``path``.
    """
    figure = _new_figure(style.width_in, style.height_in)
    draw_policy_evolution(figure.subplots(), ratios, interval_s, start_min)
    figure.suptitle(title)  # over the figure: the legend beside the axes narrows them
    return save_png(figure, path, style.dpi)


def draw_policy_evolution(ax: Any, ratios: Mapping[str, npt.ArrayLike], interval_s: float,
                          start_min: float = 0.0) -> None:
    """Draw :func:`plot_policy_evolution`'s step lines on ``ax`` (x in minutes)."""
    if not ratios:
        raise ValueError("no policies given")
    if not (np.isfinite(interval_s) and interval_s > 0):
        raise ValueError(f"interval_s must be positive, got {interval_s}")
    # beyond 10 policies the default colour cycle repeats: cycle the dash pattern with it
    colours = list(rcParams["axes.prop_cycle"].by_key()["color"])
    for index, (name, raw) in enumerate(ratios.items()):
        values = np.asarray(raw, dtype=float)
        if values.ndim != 1 or values.size == 0:
            raise ValueError(f"ratios of {name!r} must be a non-empty 1-D array, "
                             f"got shape {values.shape}")
        if not np.all((values >= 0.0) & (values <= 1.0)):
            raise ValueError(f"ratios of {name!r} must lie in [0, 1]")
        edges = start_min + np.arange(values.size + 1) * (interval_s / 60.0)
        ax.stairs(values, edges, label=str(name), linewidth=1.8, baseline=None,
                  color=colours[index % len(colours)],
                  linestyle=LINE_STYLES[(index // len(colours)) % len(LINE_STYLES)])
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("Time of day (min)" if start_min else "Time since start (min)")
    ax.set_ylabel("Share of flow on first path")
    ax.grid(alpha=0.3)
    # beside the axes, not over the lines
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", borderaxespad=0.0)



def plot_paired_differences(summary: pd.DataFrame, path: Path | str, title: str,
                            style: PlotStyle = DEFAULT_PLOT_STYLE) -> Path:
    """Mean paired TTT difference (veh·h) to the summary's paired policy with its interval.

    Args:
        summary: output of ``summarise_policies`` with ``paired_with`` (also after a CSV
            round trip); its columns before ``policy`` are the groups, one panel each.
        path: PNG file to write.
        title: figure title.
        style: figure size and resolution.

    Returns:
        ``path``. One horizontal bar per policy (the paired policy itself left out): the dot
        is the mean difference over common demand seeds, the bar its confidence interval (as
        in the summary, e.g. 95 % paired t); left of 0 is better.
    """
    found = paired_column(summary)
    if found is None:
        raise ValueError("summary has no paired difference with values")
    column, paired = found
    group_cols = list(summary.columns[: list(summary.columns).index("policy")])
    groups = split_groups(summary[summary["policy"] != paired], group_cols)
    figure, axes = _panel_grid(len(groups), style)
    for index, (key, group) in enumerate(groups):
        ax = axes[index]
        shown = group[group[column].notna()]
        y = np.arange(len(shown))[::-1]
        mean = shown[column].to_numpy(dtype=float)
        low = shown["diff_ci_low_veh_h"].to_numpy(dtype=float)
        high = shown["diff_ci_high_veh_h"].to_numpy(dtype=float)
        errors = np.nan_to_num(np.vstack([mean - low, high - mean]))
        ax.errorbar(mean, y, xerr=errors, fmt="o", capsize=4)
        ax.axvline(0.0, color="0.4", linewidth=1.0)
        ax.set_yticks(y, [str(p) for p in shown["policy"]])
        ax.set_xlabel(f"TTT − TTT({paired}) (veh·h)")
        ax.grid(axis="x", alpha=0.3)
        if group_cols:
            ax.set_title(", ".join(
                f"{col} = {value}" for col, value in zip(group_cols, key, strict=True)))
    figure.suptitle(title)
    return save_png(figure, path, style.dpi)
