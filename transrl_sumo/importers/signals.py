"""Which junctions of an imported graph get traffic lights (graph formats have no signal data).

Rules (``--signals``):

- ``arterial``: a junction is signalised when it is not a zone, no link at it (entering or
  leaving) is a freeway link (:attr:`~.model.SourceLink.freeway`: freeway merges, diverges and
  ramp junctions on the freeway side stay priority junctions), and links from at least
  :data:`MIN_APPROACHES` distinct nodes enter it (centroid connectors count: they carry
  traffic). netconvert then generates each junction's program (its default static program).
- ``none``: every junction is a priority junction.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable

from transrl_sumo.importers.model import SourceLink, SourceNode

#: Signal rules of ``--signals``.
SIGNAL_RULES = ("arterial", "none")
#: Fewest approaches (distinct upstream nodes) of a signalised junction under ``arterial``.
MIN_APPROACHES = 3


def signalised_nodes(nodes: Iterable[SourceNode], links: Iterable[SourceLink],
                     rule: str) -> frozenset[str]:
    """Ids of the nodes that get a traffic light under ``rule`` (see the module docstring)."""
    if rule == "none":
        return frozenset()
    if rule != "arterial":
        raise ValueError(f"unknown signal rule {rule!r} (one of {', '.join(SIGNAL_RULES)})")
    approaches: dict[str, set[str]] = defaultdict(set)
    freeway: set[str] = set()
    for link in links:
        approaches[link.to_node].add(link.from_node)
        if link.freeway:
            freeway.update((link.from_node, link.to_node))
    return frozenset(n.id for n in nodes if not n.zone and n.id not in freeway
                     and len(approaches[n.id]) >= MIN_APPROACHES)
