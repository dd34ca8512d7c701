"""The source formats of ``transrl-sumo import FORMAT SOURCE...``: name -> :class:`ImportFormat`.

A format is added by writing a reader module that returns a :class:`~.model.SourceNetwork` and
one entry in :data:`FORMATS`; the command line builds ``import FORMAT`` from the entry (its
positional sources, its options dataclass) and every common option of
:class:`~.config.ImportConfig`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from transrl_sumo.importers.macposts import read_macposts
from transrl_sumo.importers.model import SourceNetwork
from transrl_sumo.importers.osm import OsmOptions, read_osm
from transrl_sumo.importers.plain import PlainOptions, PlainSource
from transrl_sumo.importers.sumo_net import read_sumo
from transrl_sumo.importers.tntp import TntpOptions, read_tntp


@dataclass(frozen=True)
class ImportFormat:
    """One source format.

    Attributes:
        help: one line for ``--help``.
        sources: metavars of the positional source paths, in order (e.g. ``("NET", "TRIPS")``).
        options: frozen dataclass of the format's own :func:`~transrl_sumo.settings.setting`
            fields (``--nodes``, ...), or None if it has none.
        read: ``read(sources, options) -> SourceNetwork`` (or a :class:`~.plain.PlainSource`
            for a format whose network is netconvert's plain XML): ``sources`` one Path per
            metavar, ``options`` an instance of ``options`` (None if the format has none).
    """

    help: str
    sources: tuple[str, ...]
    options: type | None
    read: Callable[[tuple[Path, ...], Any], SourceNetwork | PlainSource]


def _read_tntp(sources: tuple[Path, ...], options: TntpOptions) -> SourceNetwork:
    net, trips = sources
    return read_tntp(net, trips, options)


FORMATS: dict[str, ImportFormat] = {
    "tntp": ImportFormat(help="a TNTP network, its trip table and optional node coordinates",
                         sources=("NET", "TRIPS"), options=TntpOptions, read=_read_tntp),
    "macposts": ImportFormat(help="a MAC-POSTS (MNM) input directory (the paper's TSMO format)",
                             sources=("DIR",), options=None,
                             read=lambda sources, _: read_macposts(sources[0])),
    "sumo": ImportFormat(help="a SUMO network and its routes, trips or flows files",
                         sources=("NET",), options=PlainOptions,
                         read=lambda sources, options: read_sumo(sources[0], options)),
    "osm": ImportFormat(help="an OpenStreetMap extract (.osm, .osm.xml, .osm.gz, .osm.pbf)",
                        sources=("FILE",), options=OsmOptions,
                        read=lambda sources, options: read_osm(sources[0], options)),
}
