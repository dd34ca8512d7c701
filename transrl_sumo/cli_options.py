"""Command-line options built from the configuration dataclasses (:mod:`transrl_sumo.settings`).

The flag comes from the field's name (or a command's table of flags), help, bounds and text
parser from the field. argparse gets no default: an option not given is not passed, so the
dataclass default applies, and a default lives only in its dataclass. argparse's own errors are
one line (:class:`ArgumentParser`).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, NoReturn

from transrl_sumo.errors import TransRLError, UsageError
from transrl_sumo.settings import Setting, default_of, settings_of


class CommandLineError(UsageError):
    """argparse refused the command line (unknown option, missing or malformed value)."""


class ArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block): they raise
    :class:`CommandLineError`, which :func:`main` prints. ``--help`` works as usual."""

    def error(self, message: str) -> NoReturn:
        # "argument --beta: must be ..." -> "--beta must be ...", as for the checks of fields
        raise CommandLineError(re.sub(r"^argument (--[\w-]+): (must|needs) ", r"\1 \2 ",
                                      message))


@dataclass(frozen=True)
class Option:
    """A command-line option bound to a configuration field."""

    owner: type
    name: str
    flag: str

    @property
    def dest(self) -> str:
        return f"{self.owner.__name__}.{self.name}"


def add_settings(parser: argparse.ArgumentParser, owner: type, names: Iterable[str], *,
                 flags: dict[str, str] | None = None,
                 required: Iterable[str] = ()) -> list[Option]:
    """Add one option per field ``names`` of the dataclass ``owner``; returns the bindings.

    The flag is ``flags[name]`` or ``--name-with-dashes`` (a boolean field that is on by
    default becomes ``--no-name``); a field without default, or listed in ``required``, is a
    required option. No default is given to argparse (see the module docstring).
    """
    fields = settings_of(owner)
    flags = flags or {}
    required = set(required)
    options = []
    for name in names:
        field, meta = fields[name]
        default = default_of(field)
        must = name in required or default is dataclasses.MISSING
        if meta.boolean:
            flag = flags.get(name) or ("--no-" if default else "--") + name.replace("_", "-")
            parser.add_argument(flag, dest=f"{owner.__name__}.{name}", action="store_const",
                                const=not default, default=argparse.SUPPRESS,
                                help=_escape(f"{'turn off: ' if default else ''}{meta.help}"))
        else:
            flag = flags.get(name) or "--" + name.replace("_", "-")
            metavar = meta.metavar or (None if meta.choices and meta.parse is None
                                       else flag.lstrip("-").upper().replace("-", "_"))
            parser.add_argument(
                flag, dest=f"{owner.__name__}.{name}", type=_converter(meta),
                action="append" if meta.repeat else "store", required=must,
                choices=meta.choices if meta.parse is None else None, metavar=metavar,
                default=argparse.SUPPRESS, help=_help(meta, None if must else default))
        options.append(Option(owner, name, flag))
    return options


def given(args: argparse.Namespace, owner: type) -> dict[str, Any]:
    """The values of ``owner``'s fields given on the command line (by field name)."""
    values = {}
    for option in getattr(args, "_options", ()):
        if option.owner is owner and hasattr(args, option.dest):
            value = getattr(args, option.dest)
            values[option.name] = tuple(value) if isinstance(value, list) else value
    return values


def config(args: argparse.Namespace, owner: type, **extra: Any) -> Any:
    """An ``owner`` instance from the options given (its defaults for the others)."""
    return owner(**given(args, owner), **extra)


def _converter(meta: Setting) -> Callable[[str], Any]:
    """argparse ``type``: the field's ``parse`` (or int/float/str); errors name the bound."""

    def convert(text: str) -> Any:
        try:
            if meta.parse is not None:
                return meta.parse(text)
            if text in meta.special:
                return text
            if meta.integer:
                return int(text)
            return float(text) if meta.number else text
        except (ValueError, TransRLError) as exc:
            problem = (str(exc) if meta.parse is not None
                       else f"must be {meta.expected(typed=True)}")
            if meta.parse is None:
                problem += f", got {text!r}"
            raise argparse.ArgumentTypeError(problem) from None

    return convert


def _help(meta: Setting, default: Any) -> str:
    """The field's help, its bounds and its default (unless None or empty)."""
    text = meta.help + (f"; {meta.bounds()}" if meta.bounds() else "")
    if default is not None and default != ():
        text += f" (default: {default})"
    return _escape(text)


def _escape(text: str) -> str:
    return text.replace("%", "%%")
