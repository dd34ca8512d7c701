"""Markdown/CSV tables and PNG figures of an evaluation."""

from __future__ import annotations

import io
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
    plot_paired_differences,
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
    assert lines[2] == "| Policy | Mean TTT ± SE (veh·h) | SD | CVaR50% | CTTRaR50% |"
    assert lines[3] == "|:---|---:|---:|---:|---:|"
    # tr: mean 1.75, SD sqrt(2.75/3) = 0.957, SE 0.957 / 2, CVaR 2.5, CTTRaR 1.0
    assert lines[4] == "| tr | 1.75 ± 0.48 | 0.96 | 2.50 | 1.00 |"
    # ue: mean 2.5, SD sqrt(5/3) = 1.291, SE 0.645, CVaR 3.5, CTTRaR 0
    assert lines[5] == "| ue | 2.50 ± 0.65 | 1.29 | 3.50 | 0.00 |"
    assert "Δ vs" not in text  # no pre-dso: no paired column, no method line
    assert "Episodes per policy: n = 4." in text
    assert "ceil(0.5·n)" in text


def test_markdown_groups_and_missing_values() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().query("policy == 'tr'").assign(beta=1.0)
    summary = summarise_policies(pd.concat([first, second]), group_by=["beta"])
    text = summary_markdown(summary, "By beta", style=TableStyle(decimals=1))
    lines = text.splitlines()
    assert lines[2] == "| Policy | Mean TTT ± SE (veh·h) | SD | CVaR10% | CTTRaR10% |"
    assert lines[4] == "| **beta = 0.5** (n = 4) |  |  |  |  |"
    assert lines[5] == "| tr | 1.8 ± 0.5 | 1.0 | 3.0 | 1.0 |"  # share 0.1: one worst episode
    assert lines[6] == "| ue | 2.5 ± 0.6 | 1.3 | 4.0 | 0.0 |"
    assert lines[7] == "| **beta = 1.0** (n = 4) |  |  |  |  |"
    assert lines[8] == "| tr | 1.8 ± 0.5 | 1.0 | 3.0 | – |"


def _with_pre_dso() -> pd.DataFrame:
    """_episodes plus pre-dso (2, 2, 3, 3 veh·h on seeds 1-4)."""
    pre = _episodes().query("policy == 'ue'").assign(policy="pre-dso")
    pre["ttt"] = np.array([2.0, 2.0, 3.0, 3.0]) * H
    return pd.concat([_episodes(), pre], ignore_index=True)


def test_markdown_shows_paired_interval_and_method() -> None:
    text = summary_markdown(summarise_policies(_with_pre_dso(), share=0.5), "Paired")
    lines = text.splitlines()
    assert lines[2] == ("| Policy | Mean TTT ± SE (veh·h) | SD | CVaR50% | CTTRaR50% | "
                        "Δ vs pre-dso [95% CI] |")
    assert lines[3] == "|:---|---:|---:|---:|---:|---:|"
    # tr - pre-dso = -1, -1, -1, 0: mean -0.75, SE 0.25, t_{0.975,3} = 3.1824 ->
    # [-1.5456, 0.0456]
    assert lines[4] == "| tr | 1.75 ± 0.48 | 0.96 | 2.50 | 1.00 | -0.75 [-1.55, 0.05] |"
    # ue - pre-dso = -1, 0, 0, 1: mean 0, SE sqrt(2/3) / 2 = 0.408 -> +-1.299
    assert lines[5] == "| ue | 2.50 ± 0.65 | 1.29 | 3.50 | 0.00 | 0.00 [-1.30, 1.30] |"
    assert lines[6] == "| pre-dso | 2.50 ± 0.29 | 0.58 | 3.00 | 0.50 | 0.00 [0.00, 0.00] |"
    method = [line for line in lines if line.startswith("Δ vs pre-dso:")]
    assert len(method) == 1
    assert "paired Student-t interval, mean ± t(n−1)·SD(Δ)/√n" in method[0]
    assert "Pooled rows" not in method[0]
    # after a CSV round trip the column is found by name; the level can be given
    back = pd.read_csv(io.StringIO(summarise_policies(_with_pre_dso(), confidence=0.9)
                                   .to_csv(index=False)))
    assert "Δ vs pre-dso [90% CI]" in summary_markdown(back, "again", confidence=0.9)
    # another reference
    other = summarise_policies(_with_pre_dso(), share=0.5, paired_with="ue")
    assert "| tr | 1.75 ± 0.48 | 0.96 | 2.50 | 1.00 | -0.75 [-1.55, 0.05] |" in (
        summary_markdown(other, "vs ue"))  # tr - ue is also -1, -1, -1, 0


def test_markdown_pooled_rows_and_groups_without_the_reference() -> None:
    first = _with_pre_dso().assign(beta=0.5)
    second = _episodes().assign(beta=1.0)  # no pre-dso here
    frame = pd.concat([first, second], ignore_index=True)
    frame["family"] = frame["policy"]
    frame["policy"] = frame["policy"].replace({"tr": "tr #0"})
    copy = frame[frame["family"] == "tr"].assign(policy="tr #1")  # same TTT: pooled = each
    summary = summarise_policies(pd.concat([frame, copy]), share=0.5, group_by=["beta"],
                                 by_family=True)
    lines = summary_markdown(summary, "Pooled").splitlines()
    assert lines[5] == ("| tr (pooled, 2 units) | 1.75 ± 0.48 | 0.96 | 2.50 | 1.00 | "
                        "-0.75 [-1.55, 0.05] |")
    assert lines[9] == "| tr (pooled, 2 units) | 1.75 ± 0.48 | 0.96 | 2.50 | 1.00 | – |"
    assert lines[10] == "| ue | 2.50 ± 0.65 | 1.29 | 3.50 | 0.00 | – |"
    assert "Pooled rows first average TTT and Δ per demand seed" in lines[-1]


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


def test_paired_differences_png(tmp_path: Path) -> None:
    frames = [_with_pre_dso().assign(beta=b) for b in (0.1, 0.2)]
    summary = summarise_policies(pd.concat(frames), group_by=["beta"])
    path = plot_paired_differences(summary, tmp_path / "diff.png", "vs pre-DSO",
                                   style=PlotStyle(dpi=40))
    _assert_png(path, round(0.6 * 2 * 8 * 40), 180)  # 2 panels side by side
    with pytest.raises(ValueError, match="no paired difference"):
        plot_paired_differences(summarise_policies(_episodes()), tmp_path / "x.png", "x")
    assert not (tmp_path / "x.png").exists()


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


def test_training_curves_with_excess_over_ue_png(tmp_path: Path) -> None:
    """With ``ue_ttt`` a third panel on top: TTT minus same-seed UE, veh·h."""
    episodes = np.arange(30)
    ue = 6000.0 + 500.0 * np.sin(episodes)  # the demand's noise, shared by the runs
    curves = {
        "sac": pd.DataFrame({"episode": episodes, "ttt": ue + 3600.0 - 60 * episodes,
                             "ue_ttt": ue, "return": 0.01 * episodes}),
        "ppo": pd.DataFrame({"episode": episodes, "ttt": ue + 1800.0}),  # no UE: TTT only
    }
    path = plot_training_curves(curves, tmp_path / "curves.png", "Training",
                                style=PlotStyle(dpi=60))
    _assert_png(path, 480, round(4.5 * 2.2 * 60))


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
