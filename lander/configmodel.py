"""One mechanism for every configuration: frozen pydantic models that check themselves.

A configuration class derives from :class:`ConfigModel` and declares its fields with the
constrained types below (or its own, each carrying an :class:`Allowed` text). Constructing
one validates every field, then any cross-field rule (a ``model_validator`` that calls
:func:`require`); the first problem is raised as one line naming the field, its value
and what is allowed, as the configuration's own ``ValueError`` subclass. Unknown fields
are refused with the list of known ones. Configurations round-trip through plain dicts
(``to_dict``/``from_dict``) for Ray tasks, MLflow and stored run files; sequences are
stored as tuples so that a configuration stays hashable.

Validation runs on construction only; reading a field is a plain attribute read, so the
environment's and the agents' per-step loops pay nothing for it.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Self

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""


@dataclass(frozen=True)
class Allowed:
    """Field metadata: what a field allows, in words (the end of its error message)."""

    text: str


def require(ok: bool, name: str, value: Any, allowed: str) -> None:
    """A cross-field rule: ``ValueError`` naming ``name`` unless ``ok`` (inside a model
    validator, where it becomes the configuration's one-line error)."""
    if not ok:
        raise ValueError(invalid_text(name, value, allowed))


def invalid_text(name: str, value: Any, allowed: str, *, wrong_type: bool = False) -> str:
    """The house phrasing of a refused value: ``NAME = VALUE is invalid; allowed: ...``."""
    verb = "has the wrong type" if wrong_type else "is invalid"
    return f"{name} = {value!r} {verb}; allowed: {allowed}"


def wanted(error: Any) -> str | None:
    """What a pydantic error says its field wanted, in words, or None where it names
    nothing (a custom validator's message)."""
    if error["type"] == "literal_error":
        return str(error["ctx"]["expected"])
    if error["type"] in _BY_ERROR:
        return _BY_ERROR[error["type"]]
    msg = str(error["msg"])
    return msg.removeprefix("Input should be ") if msg.startswith("Input should be ") else None


def as_tuple(value: Any) -> Any:
    """A list (TOML, JSON) or any other non-string iterable as a tuple; anything else
    unchanged, for the field's own type check to judge."""
    if isinstance(value, str | bytes | Mapping):
        return value
    try:
        return tuple(value)
    except TypeError:
        return value


def as_float_tuple(value: Any) -> Any:
    """:func:`as_tuple`, with numbers of any numeric type (numpy included) as floats."""
    items = as_tuple(value)
    if not isinstance(items, tuple):
        return items
    return tuple(_float(x) for x in items)


def _float(x: Any) -> Any:
    real = isinstance(x, numbers.Real) and not isinstance(x, bool)
    return float(x) if real else x


# Error types that mean "not even the right kind of value" (the rest: out of range).
_TYPE_ERRORS = frozenset(
    {"float_type", "int_type", "bool_type", "string_type", "tuple_type", "none_required"}
)
# Fallback texts for fields declared without an Allowed.
_BY_ERROR = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": "a string",
}


class ConfigModel(BaseModel):
    """Base of every configuration (see the module docstring).

    Subclasses set :attr:`config_label` (``unknown <label> field(s) ...``) and may set
    :attr:`config_error`, the ``ValueError`` subclass their callers catch.
    """

    model_config = ConfigDict(
        frozen=True, extra="forbid", strict=True, use_attribute_docstrings=True
    )

    config_label: ClassVar[str] = "configuration"
    config_error: ClassVar[type[ValueError]] = ConfigError

    def __init__(self, **data: Any) -> None:
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise self.config_error(problem_line(type(self), exc, data)) from None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        """The configuration of a dict from :meth:`to_dict` (lists read as tuples)."""
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Every field by name (JSON- and MLflow-ready apart from tuples)."""
        return {name: getattr(self, name) for name in type(self).model_fields}

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed, validated like a new configuration."""
        return type(self)(**{**self.to_dict(), **changes}) if changes else self


def problem_line(cls: type[ConfigModel], exc: ValidationError, data: Mapping[str, Any]) -> str:
    """The first problem of a failed validation of ``cls`` as one line."""
    errors = exc.errors()
    unknown = sorted(str(e["loc"][0]) for e in errors if e["type"] == "extra_forbidden")
    if unknown:
        known = sorted(cls.model_fields)
        return f"unknown {cls.config_label} field(s) {unknown}; allowed: {known}"
    first = errors[0]
    if not first["loc"]:  # a cross-field rule: its message is complete
        text = str(first["msg"]).removeprefix("Value error, ")
    else:
        name = str(first["loc"][0])
        value = data.get(name, first.get("input"))
        wrong_type = first["type"] in _TYPE_ERRORS
        text = invalid_text(name, value, _allowed(cls, name, first), wrong_type=wrong_type)
    # A union reports once per member: count fields, not errors.
    more = len({tuple(e["loc"][:1]) for e in errors}) - 1
    return text if more == 0 else f"{text} (and {more} more)"


def _allowed(cls: type[ConfigModel], name: str, error: Any) -> str:
    texts = [m.text for m in cls.model_fields[name].metadata if isinstance(m, Allowed)]
    if texts:
        return texts[-1]  # the outermost declaration wins
    return wanted(error) or str(error["msg"])


# ------------------------------------------------------------- constrained types

Number = Annotated[float, Allowed("a number")]
Finite = Annotated[float, Field(allow_inf_nan=False), Allowed("a finite number")]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False), Allowed("a finite number > 0")]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False), Allowed("a finite number >= 0")]
Fraction = Annotated[float, Field(ge=0, le=1), Allowed("a number in [0, 1]")]
Count = Annotated[int, Field(ge=1), Allowed("an integer >= 1")]
NonNegativeInt = Annotated[int, Field(ge=0), Allowed("an integer >= 0")]
LayerSizes = Annotated[
    tuple[Annotated[int, Field(gt=0)], ...],
    BeforeValidator(as_tuple),
    Field(min_length=1),
    Allowed("one or more layer sizes, each an integer > 0"),
]
"""Hidden layer sizes N1, N2, ... (a list in TOML and JSON)."""


__all__ = [
    "Allowed",
    "ConfigError",
    "ConfigModel",
    "Count",
    "Finite",
    "Fraction",
    "LayerSizes",
    "NonNegative",
    "NonNegativeInt",
    "Number",
    "Positive",
    "as_float_tuple",
    "as_tuple",
    "invalid_text",
    "problem_line",
    "require",
    "wanted",
]
