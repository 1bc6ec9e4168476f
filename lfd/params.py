"""Declared parameters: a default, the values allowed, and one-line errors naming the source, field and value.

:mod:`lfd.pipeline.stages` declares every parameter of the pipeline with :class:`Param` (and the constraints between
two or more of them with :class:`Relation`) beside the stage function that uses it; the CLI, the notebooks and
the sweep all check values against those declarations before anything runs. This module holds only the
machinery, so that reading the declarations costs no heavy import.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

__all__ = ["ParameterError", "Param", "Relation", "check"]


class ParameterError(ValueError):
    """A parameter value outside what its declaration allows: one line naming the source, field and value."""


def _quote(values: Iterable) -> str:
    return ", ".join(repr(v) for v in values)


def _num(x: float) -> str:
    """A bound as a message shows it: whole numbers in full (2**63 - 1 is not 9.22e+18), others short."""
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


@dataclass(frozen=True)
class Param:
    """One parameter of the pipeline.

    Attributes
    ----------
    name : str
        As the notebooks' ``parameters`` cells and the sweep files spell it.
    default : object
        The one default (a literal: the notebooks repeat it in their parameters cells, a test checks they agree).
    kind : type
        ``int``, ``float``, ``str`` or ``list``. ``bool`` is never taken for a number.
    doc : str
        What it is, with units.
    low, high : float, optional
        Inclusive range of a number; ``high`` is also the limit that keeps memory and time bounded.
    choices : tuple, optional
        The allowed values of a string (or the allowed items of a list).
    special : tuple
        Extra literal values allowed besides the kind, e.g. ``("auto",)`` for the number of components.
    nullable : bool
        Whether ``None`` (YAML ``null``) is allowed.
    required_items : tuple
        Items a list must contain.
    check : callable, optional
        ``check(value) -> str | None``: a further test of a value that passed the others (None when fine, else
        the reason, e.g. the map loader's message).
    allowed_text : str, optional
        How the allowed values read in messages, when the generated text would not say it well.
    explains : bool
        ``check``'s reason is a whole message (e.g. the map loader's, naming the file and field): shown as it is,
        without the value and the allowed values again.
    """

    name: str
    default: object
    kind: type
    doc: str
    low: float | None = None
    high: float | None = None
    choices: tuple | None = None
    special: tuple = ()
    nullable: bool = False
    required_items: tuple = ()
    check: Callable[[object], str | None] | None = None
    allowed_text: str | None = None
    explains: bool = False

    def allowed(self) -> str:
        """The allowed values, as a message shows them."""
        if self.allowed_text:
            text = self.allowed_text
        elif self.kind is list:
            text = "a list of " + (_quote(self.choices) if self.choices else "values")
            if self.required_items:
                text += f" including {_quote(self.required_items)}"
        elif self.choices is not None:
            text = f"one of {_quote(self.choices)}"
        elif self.kind in (int, float):
            what = "a whole number" if self.kind is int else "a number"
            if self.low is not None and self.high is not None:
                text = f"{what} from {_num(self.low)} to {_num(self.high)}"
            elif self.low is not None:
                text = f"{what} of at least {_num(self.low)}"
            elif self.high is not None:
                text = f"{what} of at most {_num(self.high)}"
            else:
                text = what
        else:
            text = f"a {self.kind.__name__}"
        extras = [repr(v) for v in self.special] + (["null"] if self.nullable else [])
        return text + (f", or {' or '.join(extras)}" if extras else "")

    def problem(self, value) -> str | None:
        """Why ``value`` is not allowed (a few words), or None when it is."""
        if value is None:
            return None if self.nullable else "is not set"
        if any(value == s and type(value) is type(s) for s in self.special):
            return None
        if self.kind in (int, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"is not {'a whole number' if self.kind is int else 'a number'}"
            if self.kind is int and not isinstance(value, int):
                return "is not a whole number"
            if isinstance(value, float) and not math.isfinite(value):
                return "is not finite"
            if self.low is not None and value < self.low:
                return f"is below the minimum {_num(self.low)}"
            if self.high is not None and value > self.high:
                return f"is above the limit {_num(self.high)}"
        elif self.kind is str:
            if not isinstance(value, str):
                return "is not text"
            if self.choices is not None and value not in self.choices:
                return "is not one of the choices"
        elif self.kind is list:
            if not isinstance(value, (list, tuple)):
                return "is not a list"
            bad = [v for v in value if self.choices is not None and v not in self.choices]
            if bad:
                return f"holds {bad[0]!r}, which is not one of the choices"
            if len(set(map(repr, value))) != len(value):
                return "names an item twice"
            missing = [v for v in self.required_items if v not in value]
            if missing:
                return f"leaves out {_quote(missing)}"
        if self.check is not None:
            return self.check(value)
        return None


@dataclass(frozen=True)
class Relation:
    """A constraint between parameters, checked when all of ``names`` are present.

    ``holds(*values)`` is called with the values in the order of ``names``; ``text`` says the rule.
    """

    names: tuple[str, ...]
    holds: Callable[..., bool]
    text: str


def check(
    values: Mapping,
    source: str,
    params: Mapping[str, Param],
    relations: Iterable[Relation] = (),
    *,
    labels: Mapping[str, str] | None = None,
) -> None:
    """Check every value of ``values`` that ``params`` declares, then every relation whose names are all present.

    Names that ``params`` does not declare are left to whoever owns them.

    Raises
    ------
    ParameterError
        At the first problem: ``"<source>: <field>: <value> <problem> (allowed: <allowed values>)"``, the field
        spelled as ``labels`` says (a command-line option, say) or by its name.
    """
    labels = labels or {}
    where = f"{source}: " if source else ""
    for name, value in values.items():
        param = params.get(name)
        if param is None:
            continue
        problem = param.problem(value)
        if problem is not None:
            if param.explains and param.check is not None and problem == param.check(value):
                raise ParameterError(f"{where}{labels.get(name, name)}: {problem}")
            raise ParameterError(f"{where}{labels.get(name, name)}: {value!r} {problem} (allowed: {param.allowed()})")
    for rel in relations:
        if all(n in values for n in rel.names):
            args = [values[n] for n in rel.names]
            if not rel.holds(*args):
                given = ", ".join(f"{labels.get(n, n)}={values[n]!r}" for n in rel.names)
                raise ParameterError(f"{where}{given}: {rel.text}")
