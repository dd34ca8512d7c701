"""Paper-style tables of a policy summary (the output of ``summarise_policies``).

The summary's columns before ``policy`` are the group columns; every table value is in veh·h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from transrl_sumo.evaluation.metrics import paired_column
from transrl_sumo.io import atomic_write_text


@dataclass(frozen=True)
class TableStyle:
    """How numbers are shown.

    Attributes:
        decimals: decimals of every veh·h value.
        missing: text shown for NaN (e.g. CTTRaR without a reference in the group).
    """

    decimals: int = 2
    missing: str = "–"


DEFAULT_TABLE_STYLE = TableStyle()

_VALUE_COLUMNS = ("sd_ttt_veh_h", "cvar_veh_h", "cttrar_veh_h")


def group_columns(summary: pd.DataFrame) -> list[str]:
    """The group columns of a summary: those before ``policy``."""
    columns = list(summary.columns)
    if "policy" not in columns:
        raise ValueError("summary has no 'policy' column")
    return columns[: columns.index("policy")]


def _percent(share: float) -> str:
    return f"{share * 100:g}%"


def _number(value: object, style: TableStyle) -> str:
    number = float(value)  # type: ignore[arg-type]
    if math.isnan(number):
        return style.missing
    return f"{number:.{style.decimals}f}"


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|")


def _headers(share: float, paired_with: str | None, confidence: float) -> list[str]:
    pct = _percent(share)
    headers = ["Policy", "Mean TTT ± SE (veh·h)", "SD", f"CVaR{pct}", f"CTTRaR{pct}"]
    if paired_with is not None:
        headers.append(f"Δ vs {_cell(paired_with)} [{_percent(confidence)} CI]")
    return headers


def _value(row: pd.Series, column: str) -> float:
    return float(row[column]) if column in row.index else math.nan


def _mean_cell(row: pd.Series, style: TableStyle) -> str:
    mean = _number(row["mean_ttt_veh_h"], style)
    se = _value(row, "se_veh_h")
    return mean if math.isnan(se) else f"{mean} ± {_number(se, style)}"


def _diff_cell(row: pd.Series, column: str, style: TableStyle) -> str:
    diff = _number(row[column], style)
    low, high = _value(row, "diff_ci_low_veh_h"), _value(row, "diff_ci_high_veh_h")
    if math.isnan(low) or math.isnan(high):
        return diff
    return f"{diff} [{_number(low, style)}, {_number(high, style)}]"


def _policy_cell(row: pd.Series) -> str:
    units = _value(row, "units")
    name = _cell(row["policy"])
    return f"{name} (pooled, {int(units)} units)" if units > 1 else name


def method_note(paired_with: str, confidence: float, pooled: bool) -> str:
    """The one-line statement of how the paired difference and its interval are computed."""
    pct = _percent(confidence)
    note = (f"Δ vs {paired_with}: mean over the n common demand seeds of TTT(policy) − "
            f"TTT({paired_with}) on the same seed; [{pct} CI]: paired Student-t interval, "
            f"mean ± t(n−1)·SD(Δ)/√n.")
    if pooled:
        note += (" Pooled rows first average TTT and Δ per demand seed over their units "
                 "(training seeds, then mismatch draws, each against its own cell's "
                 f"{paired_with}); the interval is over demand seeds, given the trained "
                 "models and draws.")
    return note


def _episodes_text(rows: pd.DataFrame) -> str:
    counts = sorted(set(rows["episodes"].astype(int).tolist()))
    return "n = " + "/".join(str(count) for count in counts)


def summary_markdown(summary: pd.DataFrame, title: str, share: float | None = None,
                     style: TableStyle = DEFAULT_TABLE_STYLE,
                     confidence: float | None = None) -> str:
    """A Markdown table with one row per policy, and one bold sub-heading row per group.

    Args:
        summary: output of ``summarise_policies`` (also after a CSV round trip).
        title: heading above the table.
        share: CVaR share for the column labels; defaults to ``summary.attrs["share"]``,
            else 0.1.
        style: number formatting.
        confidence: coverage of the difference's interval for its label; defaults to
            ``summary.attrs["confidence"]``, else 0.95.

    Returns:
        Markdown text: ``## title``, the table (values in veh·h: mean ± SE, SD, CVaR, CTTRaR
        and, if the summary has a paired difference with values, ``Δ [low, high]``), a note
        defining the columns and a line stating the method of the paired difference.
    """
    if share is None:
        share = float(summary.attrs.get("share", 0.1))
    if confidence is None:
        confidence = float(summary.attrs.get("confidence", 0.95))
    reference = str(summary.attrs.get("reference", "ue"))
    groups = group_columns(summary)
    paired = paired_column(summary)
    headers = _headers(share, paired[1] if paired else None, confidence)
    lines = [
        f"## {title}",
        "",
        "| " + " | ".join(headers) + " |",
        "|:---|" + "---:|" * (len(headers) - 1),
    ]
    blocks = (
        [(key if isinstance(key, tuple) else (key,), rows)
         for key, rows in summary.groupby(groups, sort=False, dropna=False)]
        if groups else [((), summary)]
    )
    for key, rows in blocks:
        if groups:
            label = ", ".join(f"{col} = {value}" for col, value in zip(groups, key, strict=True))
            heading = f"**{_cell(label)}** ({_episodes_text(rows)})"
            lines.append("| " + " | ".join([heading] + [""] * (len(headers) - 1)) + " |")
        for _, row in rows.iterrows():
            cells = [_policy_cell(row), _mean_cell(row, style)]
            cells += [_number(row[col], style) for col in _VALUE_COLUMNS]
            if paired:
                cells.append(_diff_cell(row, paired[0], style))
            lines.append("| " + " | ".join(cells) + " |")
    pct = _percent(share)
    note = (
        "TTT in veh·h. SE: standard error of the mean, SD/√n. "
        f"SD: sample standard deviation over episodes. CVaR{pct}: mean TTT of "
        f"the ceil({share:g}·n) worst (highest-TTT) episodes. CTTRaR{pct} = "
        f"CVaR{pct}({reference}) − CVaR{pct}(policy); positive is more reliable than "
        f"{reference}. {style.missing}: not available."
    )
    if not groups:
        note += f" Episodes per policy: {_episodes_text(summary)}."
    lines += ["", note, ""]
    if paired:
        pooled = "units" in summary.columns and bool((summary["units"] > 1).any())
        lines += [method_note(paired[1], confidence, pooled), ""]
    return "\n".join(lines)


def write_summary(summary: pd.DataFrame, out_dir: Path | str, title: str,
                  share: float | None = None, style: TableStyle = DEFAULT_TABLE_STYLE,
                  confidence: float | None = None) -> tuple[Path, Path]:
    """Write ``summary.csv`` (full precision) and ``summary.md`` atomically into ``out_dir``.

    Returns:
        The paths ``(csv_path, markdown_path)``.
    """
    out = Path(out_dir)
    csv_path = out / "summary.csv"
    md_path = out / "summary.md"
    atomic_write_text(csv_path, summary.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(md_path, summary_markdown(summary, title, share=share, style=style,
                                                confidence=confidence))
    return csv_path, md_path
