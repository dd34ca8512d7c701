"""SUMO command-line options: project defaults, expert passthrough, reserved options."""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass
from pathlib import Path

from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.model import SimulationSettings

#: Options the session sets itself; passing them again would make SUMO fail or break the
#: accounting (TTT assumes 1 s steps starting at 0), so they are refused in ``extra_args``.
RESERVED_OPTIONS = frozenset({
    "-n", "--net-file", "-a", "--additional-files", "-r", "--route-files", "--seed",
    "-b", "--begin", "-e", "--end", "--step-length", "--random", "-c", "--configuration-file",
})

#: SUMO's model and the meso options the scenario's ``[simulation]`` table sets
#: (:func:`simulation_options`): refused in ``extra_args``, whatever their value, so that the
#: mode has one source (scenario.toml, or ``--sumo-mode``) and SUMO never sees one twice.
SIMULATION_OPTIONS = {
    "--mesosim": "mode", "--meso-edgelength": "meso_edge_length",
    "--meso-junction-control": "meso_junction_control", "--meso-lane-queue": "meso_lane_queue",
    "--meso-tauff": "meso_tau_ff", "--meso-taufj": "meso_tau_fj", "--meso-taujf": "meso_tau_jf",
    "--meso-taujj": "meso_tau_jj",
}
#: SUMO's experimental link transmission model inside meso: not supported.
UNSUPPORTED_OPTIONS = frozenset({"--meso-ltm"})
#: Values SUMO reads as false for a boolean option (case-insensitive).
FALSE_VALUES = frozenset({"false", "0", "no", "off"})
#: Options naming a file SUMO writes, besides every ``--*-output``.
FILE_OPTIONS = frozenset({"--log", "-l", "--message-log", "--error-log", "--netstate-dump",
                          "--ndump"})
#: File names SUMO treats as "discard".
NULL_FILES = frozenset({"NUL", "/dev/null"})


@dataclass(frozen=True)
class SumoOptions:
    """How SUMO is run.

    Attributes:
        time_to_teleport: s a vehicle may stand before SUMO teleports it; -1 (default) disables
            teleports, which would otherwise remove queued vehicles and understate TTT. Episodes
            are always bounded by the scenario's cut-off, so a gridlock cannot run forever.
        extra_args: expert passthrough appended to the command, e.g.
            ``("--statistic-output", "stats.xml")`` or ``("--time-to-teleport", "300")``. An
            option given here replaces the project's default of the same name. The model
            (``--mesosim``) and the meso options of ``[simulation]`` are refused: they come
            from the scenario (:func:`simulation_options`); other ``--meso-*`` options
            (e.g. ``--meso-overtaking``) pass through. ``--meso-ltm`` is refused.
        gui: run ``sumo-gui`` through TraCI instead of libsumo (needs a display).
    """

    time_to_teleport: int = -1
    extra_args: tuple[str, ...] = ()
    gui: bool = False

    def __post_init__(self) -> None:
        for i, token in enumerate(self.extra_args):
            name = token.split("=", 1)[0]
            if name in RESERVED_OPTIONS:
                raise UsageError(f"SUMO option {name} is set by transrl-sumo and cannot be passed "
                                 "through (use the corresponding transrl-sumo option)")
            if name in SIMULATION_OPTIONS:
                raise UsageError(f"SUMO option {name} is set from the scenario: use "
                                 f"[simulation] {SIMULATION_OPTIONS[name]} in scenario.toml"
                                 + (" or --sumo-mode micro|meso" if name == "--mesosim" else ""))
            if name in UNSUPPORTED_OPTIONS and _switched_on(self.extra_args, i):
                raise UsageError(f"SUMO option {name} is not supported (use [simulation] "
                                 "mode = \"meso\" for SUMO's mesoscopic model)")

    @classmethod
    def from_string(cls, args: str, **kwargs: object) -> SumoOptions:
        """Build options from a shell-style string such as ``"--time-to-teleport 300"``."""
        try:
            tokens = tuple(shlex.split(args))
        except ValueError as exc:
            raise UsageError(f"cannot parse the SUMO options {args!r}: {exc}") from None
        return cls(extra_args=tokens, **kwargs)  # type: ignore[arg-type]

    def output_files(self) -> list[tuple[str, str]]:
        """(option, file) of every file ``extra_args`` asks SUMO to write."""
        files = []
        for i, token in enumerate(self.extra_args):
            name, has_value, value = token.partition("=")
            if not (name.startswith("-") and (name.endswith("-output") or name in FILE_OPTIONS)):
                continue
            if not has_value:
                if i + 1 == len(self.extra_args):
                    continue  # SUMO will refuse the missing value itself
                value = self.extra_args[i + 1]
            files.append((name, value))
        return files

    def check_output_files(self) -> None:
        """Refuse an output file whose directory is missing or not writable, before SUMO
        starts: SUMO fails on it, and after a bad ``--statistic-output`` libsumo can neither
        close nor start again in the same process. Paths are relative to the working
        directory (not checked with ``--output-prefix``).

        Raises:
            UsageError: naming the option, the file and the problem.
        """
        if any(t.partition("=")[0] == "--output-prefix" for t in self.extra_args):
            return
        for option, file in self.output_files():
            if file in NULL_FILES:
                continue
            parent = Path(file).parent
            if not parent.is_dir():
                raise UsageError(f"SUMO option {option} {file}: directory {parent} does not "
                                 "exist")
            if not os.access(parent, os.W_OK):
                raise UsageError(f"SUMO option {option} {file}: directory {parent} is not "
                                 "writable")

    def defaults(self) -> dict[str, str]:
        """Project defaults as option -> value (before ``extra_args`` overrides)."""
        return {
            "--time-to-teleport": str(self.time_to_teleport),
            "--no-step-log": "true",
            "--no-warnings": "true",
            "--duration-log.disable": "true",
        }

    def command_tail(self) -> list[str]:
        """Defaults not overridden by ``extra_args``, followed by ``extra_args``."""
        given = {t.split("=", 1)[0] for t in self.extra_args if t.startswith("-")}
        tail: list[str] = []
        for option, value in self.defaults().items():
            if option not in given:
                tail += [option, value]
        if "--statistic-output" in given and not given & {"--tripinfo-output",
                                                          "--duration-log.statistics"}:
            # SUMO fills vehicleTripStatistics only when trip statistics are collected; a
            # discarded tripinfo output enables that without printing them on stdout.
            tail += ["--tripinfo-output", "NUL"]
        return tail + list(self.extra_args)


def simulation_options(settings: SimulationSettings) -> list[str]:
    """SUMO options of the scenario's ``[simulation]`` table: none in micro (SUMO's
    default), ``--mesosim true`` and the meso model's options in meso."""
    if not settings.meso:
        return []
    return ["--mesosim", "true", "--meso-edgelength", f"{settings.meso_edge_length:g}",
            "--meso-junction-control", str(settings.meso_junction_control).lower(),
            "--meso-lane-queue", str(settings.meso_lane_queue).lower(),
            "--meso-tauff", f"{settings.meso_tau_ff:g}", "--meso-taufj",
            f"{settings.meso_tau_fj:g}", "--meso-taujf", f"{settings.meso_tau_jf:g}",
            "--meso-taujj", f"{settings.meso_tau_jj:g}"]


def _switched_on(tokens: tuple[str, ...], i: int) -> bool:
    """Whether the boolean option at ``tokens[i]`` is set to true: ``--x``, ``--x=true``,
    ``--x 1``, ``--x yes`` ... (a bare switch followed by another option, or last, is true)."""
    _, has_value, value = tokens[i].partition("=")
    if not has_value:
        following = tokens[i + 1] if i + 1 < len(tokens) else None
        if following is None or following.startswith("-"):
            return True
        value = following
    return value.strip().lower() not in FALSE_VALUES
