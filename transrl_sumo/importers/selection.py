"""Which imported ODs are controlled and which links are observed.

- Controlled: the K ODs with most demand (vehicles over the horizon) among those with at least
  2 paths; ties by OD id. When the source marks freeway links, an OD must also have a genuine
  freeway/arterial alternative: two paths whose freeway shares (freeway length / length of the
  non-connector links) differ by at least :data:`MIN_FREEWAY_SHARE_GAP`.
- Observed: a link's use is the mean demand (veh/h over the horizon) of every OD whose shortest
  path (its first) runs over it; the M links of highest use among the links of controlled paths
  that are not connectors (centroid connectors, virtual origin/destination edges) are observed;
  ties by link id; listed most used first.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

#: Least difference of freeway shares between two paths of a controlled OD (with freeways).
MIN_FREEWAY_SHARE_GAP = 0.3


@dataclass(frozen=True)
class PlannedOD:
    """One OD of the scenario to write.

    Attributes:
        id: OD id (``origin-destination`` node ids).
        origin_node, destination_node: source node ids.
        origin, destination: origin and destination edge ids.
        demand: mean demand, veh/h per scenario interval.
        paths: edge-id tuples, shortest first.
        vehicles: vehicles over the horizon.
        where: (file, "line N") of the OD in the source, or None.
        baseline: fixed path ratios of an uncontrolled OD (sum 1); None: all on the first
            (shortest) path.
    """

    id: str
    origin_node: str
    destination_node: str
    origin: str
    destination: str
    demand: tuple[float, ...]
    paths: tuple[tuple[str, ...], ...]
    vehicles: float
    where: tuple[Path, str] | None = None
    baseline: tuple[float, ...] | None = None


def controlled_ods(ods: Sequence[PlannedOD], count: int,
                   freeway_shares: dict[str, tuple[float, ...]] | None = None) -> frozenset[str]:
    """Ids of the ``count`` ODs with most vehicles that have at least 2 paths and, if
    ``freeway_shares`` (OD id -> freeway share of each path) is given, two paths whose shares
    differ by at least :data:`MIN_FREEWAY_SHARE_GAP`."""
    def genuine(od: PlannedOD) -> bool:
        if freeway_shares is None:
            return True
        shares = freeway_shares[od.id]
        return max(shares) - min(shares) >= MIN_FREEWAY_SHARE_GAP - 1e-12

    eligible = sorted((od for od in ods if len(od.paths) >= 2 and genuine(od)),
                      key=lambda od: (-od.vehicles, od.id))
    return frozenset(od.id for od in eligible[:count])


def observed_links(ods: Sequence[PlannedOD], controlled: frozenset[str],
                   connectors: frozenset[str], count: int) -> tuple[str, ...]:
    """The ``count`` most-used non-connector links on controlled paths, most used first."""
    use: dict[str, float] = defaultdict(float)
    for od in ods:
        mean = sum(od.demand) / len(od.demand)
        for link in od.paths[0]:
            use[link] += mean
    candidates = {link for od in ods if od.id in controlled for path in od.paths
                  for link in path} - connectors
    return tuple(sorted(candidates, key=lambda link: (-use[link], link))[:count])
