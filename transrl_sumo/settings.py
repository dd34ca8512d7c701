"""Configuration settings: each one defined once, with its default, help text and bounds.

A configuration is a frozen dataclass whose fields are declared with :func:`setting`; its
``__post_init__`` calls :func:`validate`, which checks every such field and raises
:class:`SettingError` naming the class, the field and the bound::

    TrainConfig.sigma must be a finite number in (0, 1], got -1.0

The command line builds its options from the same fields (default, help, text parser), so a
default lives only in its dataclass, and it reports an error on a field it exposes under the
flag the user typed (``--sigma must be ...``).

Checks: floats must be finite (NaN and inf are refused everywhere), integers must be integers
(``bool`` is not), both within ``[low, high]`` (either end open on request); ``choices`` limit a
value to a set; ``special`` values (e.g. ``"auto"``) are accepted besides numbers; ``optional``
accepts None; ``check`` is a last, field-specific test returning a problem text or None.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from transrl_sumo.errors import UsageError

#: Largest seed: SUMO's ``--seed`` is a C ``int``; seeds are ``[0, SEED_MAX]`` everywhere.
SEED_MAX = 2**31 - 1
#: Most episodes one command may ask for (a paper-scale run is a few hundred).
MAX_EPISODES = 100_000
#: Most parallel worker processes (each runs one SUMO; far beyond any single machine's cores).
MAX_WORKERS = 64

_KEY = "transrl_sumo.setting"


class SettingError(UsageError):
    """A configuration field holds an invalid value.

    Attributes:
        owner: the configuration class; field: the field's name; problem: what is wrong,
            with the bound (``"must be an integer >= 1, got 0"``).
        typed_problem: the same for a value typed on the command line, where an optional
            field's None cannot be typed (it is the flag left out), so it is not offered.
    """

    def __init__(self, owner: type, field: str, problem: str,
                 typed_problem: str | None = None) -> None:
        self.owner = owner
        self.field = field
        self.problem = problem
        self.typed_problem = problem if typed_problem is None else typed_problem
        super().__init__(f"{owner.__name__}.{field} {problem}")


@dataclass(frozen=True)
class Setting:
    """What :func:`setting` records about a field (``dataclasses.Field.metadata``)."""

    help: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    number: bool = False
    boolean: bool = False
    choices: tuple[Any, ...] | None = None
    special: tuple[str, ...] = ()
    optional: bool = False
    check: Callable[[Any], str | None] | None = None
    why: str | None = None
    parse: Callable[[str], Any] | None = None
    metavar: str | None = None
    repeat: bool = False

    def bounds(self) -> str:
        """``"in (0, 1]"``, ``">= 1"``, ``"<= 5"`` or ``""``."""
        low, high = self.low, self.high
        if low is not None and high is not None:
            return (f"in {'(' if self.low_open else '['}{_number(low)}, {_number(high)}"
                    f"{')' if self.high_open else ']'}")
        if low is not None:
            return f"{'>' if self.low_open else '>='} {_number(low)}"
        if high is not None:
            return f"{'<' if self.high_open else '<='} {_number(high)}"
        return ""

    def expected(self, typed: bool = False) -> str:
        """What a valid value is, in words (the part after "must be"); ``typed``: for a value
        typed as a flag's argument (no "or None": leaving the flag out gives None)."""
        if self.choices is not None:
            text = "one of " + ", ".join(str(c) for c in self.choices)
        elif self.boolean:
            text = "True or False"
        else:
            text = "an integer" if self.integer else "a finite number"
            if self.bounds():
                text += " " + self.bounds()
        if self.special:
            text += "".join(f" or {s!r}" for s in self.special)
        if self.optional and not typed:
            text += " or None"
        return text + (f" ({self.why})" if self.why else "")

    def problem(self, value: Any, typed: bool = False) -> str | None:
        """None if ``value`` is valid, else ``"must be ..., got ..."`` (or ``check``'s text);
        ``typed`` as in :meth:`expected`."""
        if value is None:
            return None if self.optional else f"must be {self.expected(typed)}, got None"
        if isinstance(value, str) and value in self.special:
            return None
        if not self._valid_kind(value):
            return f"must be {self.expected(typed)}, got {_show(value)}"
        return self.check(value) if self.check is not None else None

    def _valid_kind(self, value: Any) -> bool:
        if self.choices is not None:
            return any(type(value) is type(c) and value == c for c in self.choices)
        if self.boolean:
            return isinstance(value, bool)
        if self.integer:
            return (isinstance(value, numbers.Integral) and not isinstance(value, bool)
                    and self._in_bounds(float(value)))
        if self.number:
            return (isinstance(value, numbers.Real) and not isinstance(value, bool)
                    and math.isfinite(float(value)) and self._in_bounds(float(value)))
        return True

    def _in_bounds(self, x: float) -> bool:
        if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
            return False
        return not (self.high is not None
                    and (x > self.high or (self.high_open and x == self.high)))


def setting(default: Any = dataclasses.MISSING, *, help: str,
            low: float | None = None, high: float | None = None, low_open: bool = False,
            high_open: bool = False, integer: bool | None = None,
            choices: tuple[Any, ...] | None = None, special: tuple[str, ...] = (),
            optional: bool | None = None, check: Callable[[Any], str | None] | None = None,
            why: str | None = None, parse: Callable[[str], Any] | None = None,
            metavar: str | None = None, repeat: bool = False) -> Any:
    """A dataclass field with its default, help text and bounds (see the module docstring).

    ``integer`` defaults to "the default is an int"; numbers without ``integer`` are floats
    (any real, finite, in bounds); ``optional`` defaults to "the default is None". ``why`` is
    added to the message (and the help) to say where a bound comes from. ``parse`` turns the
    command-line text into a value (default: int, float or str after the kind); ``repeat``
    makes the option repeatable, collecting a tuple. A default must pass its own checks.
    """
    sample = None if default is dataclasses.MISSING else default
    boolean = isinstance(sample, bool)
    if integer is None:
        integer = isinstance(sample, int) and not boolean and choices is None
    number = (not integer and not boolean and choices is None
              and (isinstance(sample, float) or low is not None or high is not None))
    meta = Setting(help=help, low=low, high=high, low_open=low_open, high_open=high_open,
                   integer=integer, number=number, boolean=boolean,
                   choices=tuple(choices) if choices is not None else None,
                   special=tuple(special),
                   optional=(sample is None and default is not dataclasses.MISSING)
                   if optional is None else optional,
                   check=check, why=why, parse=parse, metavar=metavar, repeat=repeat)
    if default is not dataclasses.MISSING and (problem := meta.problem(default)) is not None:
        raise ValueError(f"the default {default!r} of a setting {problem}")  # a bug, not input
    return dataclasses.field(default=default, metadata={_KEY: meta})


def seed_setting(default: int = 0, *, help: str, **kwargs: Any) -> Any:
    """An integer seed in ``[0, SEED_MAX]``."""
    return setting(default, help=help, low=0, high=SEED_MAX, integer=True, **kwargs)


def check_seed_span(owner: type, seed: int, episodes: int) -> None:
    """Episodes run with seeds ``seed .. seed + episodes - 1``: all must be valid seeds.

    Raises:
        SettingError: on ``owner.episodes``, naming the largest count allowed.
    """
    if seed + episodes - 1 > SEED_MAX:
        raise SettingError(owner, "episodes",
                           f"must be <= {SEED_MAX - seed + 1} with seed {seed} (episode seeds "
                           f"run to seed + episodes - 1 <= {SEED_MAX}), got {episodes}")


def setting_of(field: dataclasses.Field) -> Setting | None:
    """The :class:`Setting` of a field declared with :func:`setting`, else None."""
    return field.metadata.get(_KEY)


def settings_of(owner: type) -> dict[str, tuple[dataclasses.Field, Setting]]:
    """Field name -> (field, setting) for every field of ``owner`` declared with
    :func:`setting`, in declaration order."""
    return {f.name: (f, meta) for f in dataclasses.fields(owner)
            if (meta := setting_of(f)) is not None}


def validate(instance: Any) -> None:
    """Check every setting of a dataclass instance (call it from ``__post_init__``).

    Raises:
        SettingError: for the first invalid field, naming the class, the field and the bound.
    """
    for name, (_, meta) in settings_of(type(instance)).items():
        value = getattr(instance, name)
        problem = meta.problem(value)
        if problem is not None:
            raise SettingError(type(instance), name, problem, meta.problem(value, typed=True))


def check_setting(owner: type, name: str, value: Any) -> Any:
    """Check ``value`` against the setting ``owner.name`` (for a value that is not stored in an
    instance, e.g. a function argument); returns ``value``.

    Raises:
        SettingError: if the value is invalid.
    """
    _, meta = settings_of(owner)[name]
    problem = meta.problem(value)
    if problem is not None:
        raise SettingError(owner, name, problem, meta.problem(value, typed=True))
    return value


def default_of(field: dataclasses.Field) -> Any:
    """The default of a field (calling its ``default_factory``), or ``dataclasses.MISSING``."""
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def distinct_names(value: Any) -> str | None:
    """A ``check``: a tuple of distinct, non-empty strings (e.g. policy or incident names)."""
    if not isinstance(value, tuple) or not all(isinstance(v, str) and v for v in value):
        return f"must be a tuple of non-empty names, got {_show(value)}"
    repeated = sorted({v for v in value if value.count(v) > 1})
    if repeated:
        return f"names {', '.join(map(repr, repeated))} more than once, got {_show(value)}"
    return None


def _number(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _show(value: Any) -> str:
    """``repr`` of a value, plain for numpy scalars (``-1.0``, not ``np.float64(-1.0)``)."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return str(int(value))
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return repr(float(value))
    return repr(value)
