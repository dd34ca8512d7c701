"""The DODE figures: observed against estimated link counts or speeds (prior and estimate)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from transrl_sumo.estimation.dode import r_squared
from transrl_sumo.io import atomic_path


def counts_scatter(observed: np.ndarray, prior: np.ndarray, estimated: np.ndarray, path: Path,
                   title: str, quantity: str = "count (veh per count interval)") -> None:
    """Scatter of observed vs CTM counts (or another ``quantity``, e.g. speeds) of the prior
    and of the estimate, with the 45-degree line and each R^2; written atomically as PNG."""
    figure = Figure(figsize=(5.5, 5.0), dpi=120)
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    top = float(max(observed.max(), prior.max(), estimated.max(), 1.0)) * 1.05
    ax.plot([0, top], [0, top], color="0.6", linewidth=1)
    ax.scatter(observed, prior, s=14, color="tab:gray", alpha=0.7,
               label=f"prior (R² = {r_squared(observed, prior):.3f})")
    ax.scatter(observed, estimated, s=14, color="tab:blue",
               label=f"estimate (R² = {r_squared(observed, estimated):.3f})")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_xlabel(f"observed {quantity}")
    ax.set_ylabel(f"CTM {quantity}")
    ax.set_title(title)
    ax.legend(loc="upper left")
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, format="png")
