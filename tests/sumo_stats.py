"""Readers of SUMO's own output files, used to check the environment's accounting."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path


def trip_statistics(statistic_output: Path) -> dict[str, float]:
    """Attributes of ``vehicleTripStatistics`` and ``vehicles`` in a --statistic-output file."""
    root = ET.parse(statistic_output).getroot()
    stats = {k: float(v) for k, v in root.find("vehicleTripStatistics").attrib.items()}
    stats.update({f"vehicles_{k}": float(v) for k, v in root.find("vehicles").attrib.items()})
    stats["teleports_total"] = float(root.find("teleports").get("total"))
    return stats


def trip_arrivals(tripinfo_output: Path) -> dict[str, tuple[float, float]]:
    """vehicle id -> (depart, arrival) from a --tripinfo-output file (arrived vehicles only)."""
    root = ET.parse(tripinfo_output).getroot()
    return {t.get("id"): (float(t.get("depart")), float(t.get("arrival")))
            for t in root.iter("tripinfo")}
