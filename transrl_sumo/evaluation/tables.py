"""Paper-style tables of a policy summary (the output of ``summarise_policies``).

The summary's columns before ``policy`` are the group columns; every table value is in veh·h.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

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

_VALUE_COLUMNS = ("mean_ttt_veh_h", "sd_ttt_veh_h", "cvar_veh_h", "cttrar_veh_h")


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


def _headers(share: float) -> list[str]:
    pct = _percent(share)
    return ["Policy", "Mean TTT (veh·h)", "SD", f"CVaR{pct}", f"CTTRaR{pct}"]


def _episodes_text(rows: pd.DataFrame) -> str:
    counts = sorted(set(rows["episodes"].astype(int).tolist()))
    return "n = " + "/".join(str(count) for count in counts)


def summary_markdown(summary: pd.DataFrame, title: str, share: float | None = None,
                     style: TableStyle = DEFAULT_TABLE_STYLE) -> str:
    """A Markdown table with one row per policy, and one bold sub-heading row per group.

    Args:
        summary: output of ``summarise_policies`` (also after a CSV round trip).
        title: heading above the table.
        share: CVaR share for the column labels; defaults to ``summary.attrs["share"]``,
            else 0.1.
        style: number formatting.

    Returns:
        Markdown text: ``## title``, the table (values in veh·h), and a note defining the
        columns.
    """
    if share is None:
        share = float(summary.attrs.get("share", 0.1))
    reference = str(summary.attrs.get("reference", "ue"))
    groups = group_columns(summary)
    headers = _headers(share)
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
            cells = [_cell(row["policy"])] + [_number(row[col], style) for col in _VALUE_COLUMNS]
            lines.append("| " + " | ".join(cells) + " |")
    pct = _percent(share)
    note = (
        f"TTT in veh·h. SD: sample standard deviation over episodes. CVaR{pct}: mean TTT of "
        f"the ceil({share:g}·n) worst (highest-TTT) episodes. CTTRaR{pct} = "
        f"CVaR{pct}({reference}) − CVaR{pct}(policy); positive is more reliable than "
        f"{reference}. {style.missing}: not available."
    )
    if not groups:
        note += f" Episodes per policy: {_episodes_text(summary)}."
    lines += ["", note, ""]
    return "\n".join(lines)


def write_summary(summary: pd.DataFrame, out_dir: Path | str, title: str,
                  share: float | None = None,
                  style: TableStyle = DEFAULT_TABLE_STYLE) -> tuple[Path, Path]:
    """Write ``summary.csv`` (full precision) and ``summary.md`` atomically into ``out_dir``.

    Returns:
        The paths ``(csv_path, markdown_path)``.
    """
    out = Path(out_dir)
    csv_path = out / "summary.csv"
    md_path = out / "summary.md"
    atomic_write_text(csv_path, summary.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(md_path, summary_markdown(summary, title, share=share, style=style))
    return csv_path, md_path
