"""The keys of a scenario file, one table per section: the one source of every default.

Each reader (scenarios/robots.py, scenarios/linear.py) declares its sections as
:class:`Section` tables of :class:`Key` entries (name, default, unit, meaning). The reader takes
its defaults from them and nowhere else, :func:`scenarios.check_keys` refuses a key a table
does not list, and the generated page ``docs/scenarios.md`` lists them. A default that a
configuration dataclass already holds (``models.SceneConfig``, ``models.TerrainConfig``, the
push, drive and sensor configurations, the radio's ``ChannelConfig``, the trigger classes) is
read from that dataclass with :func:`field_default`, so it is written once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


class _Required:
    """The default of a key that must be given."""

    def __repr__(self) -> str:
        return "required"


#: The default of a key the table must give.
REQUIRED = _Required()


@dataclass(frozen=True)
class Key:
    """One key of a section.

    Attributes:
        name: the key as written in the file.
        default: its value when absent (:data:`REQUIRED`: must be given; None: automatic,
            the meaning says what is used).
        unit: its unit ("" for none, "-" for a dimensionless number).
        doc: what it means and which values are valid.
    """

    name: str
    default: object
    unit: str
    doc: str


@dataclass(frozen=True)
class Section:
    """A table of a scenario file (``[team]``, ``[trigger.dynamic]``, ``[[patches]]``, ...)."""

    name: str
    doc: str
    keys: tuple[Key, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys)

    @property
    def required(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keys if k.default is REQUIRED)

    def default(self, name: str):
        """The default of key ``name`` (KeyError for a key the section does not have)."""
        for k in self.keys:
            if k.name == name:
                return k.default
        raise KeyError(name)

    def get(self, table: dict, name: str):
        """``table[name]``, or this section's default for it."""
        return table[name] if name in table else self.default(name)


def field_default(cls, name: str):
    """The default of field ``name`` of dataclass ``cls`` (``default_factory`` called)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            return REQUIRED
    raise KeyError(f"{cls.__name__} has no field {name!r}")
