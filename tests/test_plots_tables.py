"""Markdown/CSV tables and PNG figures of an evaluation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib import image
from matplotlib.figure import Figure

from transrl_sumo.evaluation.metrics import summarise_policies
from transrl_sumo.evaluation.plots import (
    PlotStyle,
    draw_policy_evolution,
    plot_policy_evolution,
    plot_training_curves,
    plot_ttt_distribution,
)
from transrl_sumo.evaluation.tables import TableStyle, summary_markdown, write_summary

H = 3600.0
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _episodes() -> pd.DataFrame:
    rows = []
    for seed, tr_h, ue_h in zip([1, 2, 3, 4], [1, 1, 2, 3], [1, 2, 3, 4], strict=True):
        rows.append({"policy": "tr", "episode": seed - 1, "seed": seed, "ttt": tr_h * H})
        rows.append({"policy": "ue", "episode": seed - 1, "seed": seed, "ttt": ue_h * H})
    frame = pd.DataFrame(rows)
    frame["arrived"] = 100
    frame["teleports"] = 0
    return frame


def _assert_png(path: Path, width_px: int | None = None, height_px: int | None = None) -> None:
    assert path.is_file() and path.stat().st_size > 0
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    pixels = image.imread(path)
    assert pixels.ndim == 3
    if width_px is not None:
        assert pixels.shape[:2] == (height_px, width_px)
    assert not list(path.parent.glob(f".{path.name}.*"))  # no temporary file left


def test_markdown_holds_formatted_numbers() -> None:
    summary = summarise_policies(_episodes(), share=0.5)
    text = summary_markdown(summary, "Tiny network")
    lines = text.splitlines()
    assert lines[0] == "## Tiny network"
    assert lines[2] == "| Policy | Mean TTT (veh·h) | SD | CVaR50% | CTTRaR50% |"
    assert lines[3] == "|:---|---:|---:|---:|---:|"
    # tr: mean 1.75, SD sqrt(2.75/3) = 0.957, CVaR 2.5, CTTRaR 1.0
    assert lines[4] == "| tr | 1.75 | 0.96 | 2.50 | 1.00 |"
    # ue: mean 2.5, SD sqrt(5/3) = 1.291, CVaR 3.5, CTTRaR 0
    assert lines[5] == "| ue | 2.50 | 1.29 | 3.50 | 0.00 |"
    assert "Episodes per policy: n = 4." in text
    assert "ceil(0.5·n)" in text


def test_markdown_groups_and_missing_values() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().query("policy == 'tr'").assign(beta=1.0)
    summary = summarise_policies(pd.concat([first, second]), group_by=["beta"])
    text = summary_markdown(summary, "By beta", style=TableStyle(decimals=1))
    lines = text.splitlines()
    assert lines[2] == "| Policy | Mean TTT (veh·h) | SD | CVaR10% | CTTRaR10% |"
    assert lines[4] == "| **beta = 0.5** (n = 4) |  |  |  |  |"
    assert lines[5] == "| tr | 1.8 | 1.0 | 3.0 | 1.0 |"  # share 0.1: one worst episode
    assert lines[6] == "| ue | 2.5 | 1.3 | 4.0 | 0.0 |"
    assert lines[7] == "| **beta = 1.0** (n = 4) |  |  |  |  |"
    assert lines[8] == "| tr | 1.8 | 1.0 | 3.0 | – |"


def test_write_summary_files(tmp_path: Path) -> None:
    summary = summarise_policies(_episodes(), share=0.5)
    csv_path, md_path = write_summary(summary, tmp_path / "out", "Tiny network")
    assert csv_path == tmp_path / "out" / "summary.csv"
    assert md_path == tmp_path / "out" / "summary.md"
    back = pd.read_csv(csv_path)
    pd.testing.assert_frame_equal(back, summary, check_dtype=False)
    assert md_path.read_text(encoding="utf-8") == summary_markdown(summary, "Tiny network")
    # the CSV keeps no share: the labels then need it explicitly
    assert "CVaR50%" in summary_markdown(back, "again", share=0.5)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["summary.csv", "summary.md"]


def test_ttt_distribution_png(tmp_path: Path) -> None:
    style = PlotStyle(dpi=50, width_in=6.0, height_in=4.0)
    path = plot_ttt_distribution(_episodes(), tmp_path / "ttt.png", "TTT", style=style)
    assert path == tmp_path / "ttt.png"
    _assert_png(path, 300, 200)


def test_ttt_distribution_grouped_png(tmp_path: Path) -> None:
    frames = [_episodes().assign(beta=b) for b in (0.25, 0.5, 1.0, 2.0)]
    path = plot_ttt_distribution(pd.concat(frames), tmp_path / "sub" / "ttt.png", "By beta",
                                 group_by=["beta"], style=PlotStyle(dpi=40))
    # 4 panels, 3 per row: 2 rows of 4.5 in, 3 x 0.6 x 8 in wide
    _assert_png(path, round(0.6 * 3 * 8 * 40), 2 * 180)


def test_training_curves_png(tmp_path: Path) -> None:
    episodes = np.arange(50)
    curves = {
        "transrl": pd.DataFrame({"episode": episodes, "ttt": 7200.0 - 20 * episodes,
                                 "return": -2.0 + 0.01 * episodes}),
        "sac": pd.DataFrame({"episode": episodes, "ttt": 7500.0 - 10 * episodes}),
    }
    path = plot_training_curves(curves, tmp_path / "curves.png", "Training",
                                style=PlotStyle(dpi=60))
    _assert_png(path, 480, round(4.5 * 1.6 * 60))
    with pytest.raises(ValueError, match="lacks columns"):
        plot_training_curves({"bad": pd.DataFrame({"episode": [0]})}, tmp_path / "x.png", "x")


def test_policy_evolution_png(tmp_path: Path) -> None:
    ratios = {
        "TransRL": np.array([0.5, 0.6, 0.7, 0.6]),
        "SAC": np.array([0.4, 0.5, 0.5, 0.5]),
        "pre-DSO": np.full(4, 0.55),
        "DSO": [0.5, 0.65, 0.7, 0.62],
    }
    path = plot_policy_evolution(ratios, tmp_path / "evolution.png", "First-path share",
                                 interval_s=300, start_min=420)
    _assert_png(path, 960, 540)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        plot_policy_evolution({"bad": [1.5]}, tmp_path / "bad.png", "x", interval_s=300)
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("interval_s,start_min", [(300, 0.0), (60, 0.0), (900, 420.0)])
def test_policy_evolution_x_axis_follows_the_interval(interval_s: float,
                                                      start_min: float) -> None:
    ax = Figure().subplots()
    draw_policy_evolution(ax, {"a": [0.2, 0.4, 0.6], "b": [1.0, 0.0, 0.5]}, interval_s,
                          start_min)
    for patch in ax.patches:  # one StepPatch per policy
        _, edges, _ = patch.get_data()
        # 3 intervals of interval_s seconds each, in minutes from start_min
        np.testing.assert_allclose(edges, start_min + np.array([0, 1, 2, 3]) * interval_s / 60)


def test_png_replaces_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "ttt.png"
    target.write_bytes(b"old")
    plot_ttt_distribution(_episodes(), target, "TTT", style=PlotStyle(dpi=30))
    _assert_png(target)
