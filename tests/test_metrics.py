"""Reliability metrics against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from transrl_sumo.evaluation.metrics import (
    cttrar,
    cvar,
    summarise_policies,
    tail_count,
    worse_than_reference_share,
)

H = 3600.0  # veh·s per veh·h


def test_cvar_takes_the_ceil_share_largest_values() -> None:
    values = list(range(1, 11))
    assert cvar(values, 0.1) == 10.0
    assert cvar(values, 0.25) == 9.0  # ceil(2.5) = 3 largest: (8 + 9 + 10) / 3
    assert cvar(values, 0.2) == 9.5
    assert cvar(values, 1.0) == 5.5
    assert cvar(np.array(values[::-1]), 0.3) == 9.0  # order does not matter


def test_cvar_tail_count_is_robust_to_float_noise() -> None:
    assert 0.07 * 100 > 7  # 7.000000000000001
    assert tail_count(100, 0.07) == 7
    assert cvar(np.arange(1.0, 101.0), 0.07) == 97.0  # mean of 94..100
    assert tail_count(30, 0.1) == 3
    assert tail_count(5, 0.1) == 1  # ceil(0.5)


@pytest.mark.parametrize("values,share", [([], 0.1), ([1.0, math.nan], 0.1),
                                          ([1.0, 2.0], 0.0), ([1.0, 2.0], 1.5),
                                          ([[1.0, 2.0]], 0.1)])
def test_cvar_rejects_bad_input(values: list, share: float) -> None:
    with pytest.raises(ValueError):
        cvar(values, share)


def test_cttrar_by_hand() -> None:
    reference = [10.0, 20.0, 30.0, 40.0, 50.0]
    method = [12.0, 18.0, 25.0, 30.0, 34.0]
    # share 0.4 -> ceil(2) = 2 worst: UE (40 + 50) / 2 = 45, method (30 + 34) / 2 = 32
    assert cttrar(reference, method, 0.4) == pytest.approx(13.0)
    # share 0.1 -> ceil(0.5) = 1 worst: 50 - 34
    assert cttrar(reference, method, 0.1) == pytest.approx(16.0)
    assert cttrar(method, reference, 0.1) == pytest.approx(-16.0)


def test_worse_than_reference_share_by_hand() -> None:
    assert worse_than_reference_share([1.0, 5.0, 3.0, 4.0], [2.0, 4.0, 3.0, 1.0]) == 0.5
    assert worse_than_reference_share([1.0, 2.0], [3.0, 4.0]) == 0.0
    with pytest.raises(ValueError, match="paired"):
        worse_than_reference_share([1.0, 2.0], [1.0])


def _episodes() -> pd.DataFrame:
    """Two policies on seeds 1-4; TTT in veh·s (hours x 3600). ``tr`` appears first."""
    rows = []
    for seed, tr_h, ue_h in zip([1, 2, 3, 4], [1, 1, 2, 3], [1, 2, 3, 4], strict=True):
        rows.append({"policy": "tr", "seed": seed, "ttt": tr_h * H})
        rows.append({"policy": "ue", "seed": seed, "ttt": ue_h * H})
    frame = pd.DataFrame(rows)
    frame["episode"] = frame["seed"] - 1
    frame["arrived"] = 100
    frame["teleports"] = 0
    return frame


def test_summarise_policies_every_value() -> None:
    summary = summarise_policies(_episodes(), reference="ue", share=0.5)
    assert list(summary.columns) == ["policy", "episodes", "mean_ttt_veh_h", "sd_ttt_veh_h",
                                     "cvar_veh_h", "cttrar_veh_h", "improvement_vs_reference"]
    assert summary["policy"].tolist() == ["tr", "ue"]
    tr, ue = summary.iloc[0], summary.iloc[1]
    assert tr["episodes"] == 4 and ue["episodes"] == 4
    # tr: 1, 1, 2, 3 veh·h
    assert tr["mean_ttt_veh_h"] == pytest.approx(1.75)
    assert tr["sd_ttt_veh_h"] == pytest.approx(math.sqrt(2.75 / 3))
    assert tr["cvar_veh_h"] == pytest.approx(2.5)  # ceil(0.5 * 4) = 2 worst: (2 + 3) / 2
    assert tr["cttrar_veh_h"] == pytest.approx(1.0)  # 3.5 - 2.5
    assert tr["improvement_vs_reference"] == pytest.approx(0.3)  # 1 - 1.75 / 2.5
    # ue: 1, 2, 3, 4 veh·h
    assert ue["mean_ttt_veh_h"] == pytest.approx(2.5)
    assert ue["sd_ttt_veh_h"] == pytest.approx(math.sqrt(5 / 3))
    assert ue["cvar_veh_h"] == pytest.approx(3.5)
    assert ue["cttrar_veh_h"] == 0.0
    assert ue["improvement_vs_reference"] == 0.0
    assert summary.attrs == {"share": 0.5, "reference": "ue"}


def test_summarise_policies_groups_and_missing_reference() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().query("policy == 'tr'").assign(beta=1.0)
    summary = summarise_policies(pd.concat([first, second]), share=0.25, group_by=["beta"])
    assert list(summary.columns)[:2] == ["beta", "policy"]
    assert summary["beta"].tolist() == [0.5, 0.5, 1.0]
    assert summary["policy"].tolist() == ["tr", "ue", "tr"]
    # share 0.25 -> one worst episode: tr 3, ue 4
    assert summary["cvar_veh_h"].tolist() == pytest.approx([3.0, 4.0, 3.0])
    assert summary["cttrar_veh_h"].iloc[0] == pytest.approx(1.0)
    assert math.isnan(summary["cttrar_veh_h"].iloc[2])
    assert math.isnan(summary["improvement_vs_reference"].iloc[2])
    assert summary["mean_ttt_veh_h"].iloc[2] == pytest.approx(1.75)


def test_single_episode_has_nan_sd() -> None:
    frame = pd.DataFrame({"policy": ["ue"], "seed": [7], "ttt": [7200.0]})
    summary = summarise_policies(frame)
    assert math.isnan(summary["sd_ttt_veh_h"].iloc[0])
    assert summary["cvar_veh_h"].iloc[0] == 2.0


def test_different_seed_sets_raise() -> None:
    frame = _episodes()
    frame.loc[(frame["policy"] == "tr") & (frame["seed"] == 4), "seed"] = 9
    with pytest.raises(ValueError, match=r"different seed sets.*lacks seeds \[4\].*extra "
                                         r"seeds \[9\]"):
        summarise_policies(frame)


def test_seed_check_is_per_group() -> None:
    first = _episodes().assign(beta=0.5)
    second = _episodes().assign(beta=1.0)
    second = second[~((second["policy"] == "ue") & (second["seed"] == 2))]
    with pytest.raises(ValueError, match="beta=1.0"):
        summarise_policies(pd.concat([first, second]), group_by=["beta"])
    # without grouping the union of seeds per policy is equal but seeds repeat
    with pytest.raises(ValueError, match="more than once"):
        summarise_policies(pd.concat([first, second]))


def test_summarise_rejects_missing_columns_and_nan() -> None:
    with pytest.raises(ValueError, match="lack columns"):
        summarise_policies(_episodes().drop(columns="seed"))
    with pytest.raises(ValueError, match="lack columns"):
        summarise_policies(_episodes(), group_by=["beta"])
    frame = _episodes()
    frame.loc[0, "ttt"] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        summarise_policies(frame)
