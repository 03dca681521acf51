"""Frozen dataclasses of named physical quantities with units and allowed ranges, and their TOML form.

Every field is declared with `quantity(unit, low, high, doc)`; construction checks each value and a
bad one raises the class's error naming the field, its unit and the allowed range.
"""
from __future__ import annotations

import inspect
import math
import numbers
import tomllib
from dataclasses import MISSING, asdict, field, fields
from dataclasses import replace as _dataclass_replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import tomli_w

from .errors import ValidationError


def is_number(value: Any) -> bool:
    """A real number: a Python or numpy int or float, never a bool.

    Parameters
    ----------
    value : object
        The value checked.

    Returns
    -------
    bool
        Whether it is one.
    """
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def quantity(unit: str, low: float, high: float, doc: str, *, low_open: bool = False, default: Any = MISSING) -> Any:
    """A dataclass field with its unit, allowed range [low, high] ((low, high] if low_open) and reason.

    Parameters
    ----------
    unit : str
        The field's unit, e.g. ``"N/m"`` (``"-"``: dimensionless).
    low, high : float
        The allowed range, in that unit.
    doc : str
        What the quantity is and where its value comes from.
    low_open : bool
        The range excludes low.
    default : Any
        The field's default value; none if omitted.

    Returns
    -------
    dataclasses.Field
        The field, with the unit, range and doc as its metadata.
    """
    meta = {"unit": unit, "low": low, "high": high, "low_open": low_open, "doc": doc}
    return field(metadata=meta) if default is MISSING else field(default=default, metadata=meta)


def time_series(t_s: Any, values: Any, name: str, unit: str, error: type[ValidationError]
                ) -> tuple[np.ndarray, np.ndarray]:
    """A validated time series: 1-D float arrays of equal length ≥ 1, finite, t_s from 0 strictly increasing.

    Parameters
    ----------
    t_s : array_like
        Sample times [s].
    values : array_like
        The values at those times.
    name, unit : str
        The values' name and unit, for the messages.
    error : type
        The ValidationError subclass to raise.

    Returns
    -------
    tuple of ndarray
        (t_s, values) as float arrays.
    """
    t, v = np.asarray(t_s, dtype=float), np.asarray(values, dtype=float)
    if t.ndim != 1 or t.shape != v.shape or t.size < 1:
        raise error(f"t_s and {name} must be 1-D of equal length ≥ 1, got {t.shape}, {v.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise error(f"t_s [s] and {name} [{unit}] must be finite")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise error(f"t_s [s] must start at 0 and increase strictly, got {t[:5]}...")
    return t, v


def document_quantities(cls: type) -> type:
    """Class decorator: append a numpydoc Parameters section made from the quantities' unit, range and doc.

    Parameters
    ----------
    cls : type
        A dataclass whose fields were declared with `quantity`.

    Returns
    -------
    type
        The same class, its docstring completed.
    """
    entries = []
    for f_ in fields(cls):
        meta = f_.metadata
        entries.append(f"{f_.name} : float\n    {meta['doc'][:1].upper()}{meta['doc'][1:]} [{meta['unit']}], "
                       f"allowed {_interval(meta, '{:g}')}.")
    doc = inspect.cleandoc(cls.__doc__ or "")
    cls.__doc__ = f"{doc}\n\nParameters\n----------\n" + "\n".join(entries) + "\n"
    return cls


def _interval(meta: dict, number: str = "{}") -> str:
    """The allowed range as an interval: "(0.0, inf)" — an infinite bound is never allowed, so it is open."""
    low, high = meta["low"], meta["high"]
    left = "(" if meta["low_open"] or math.isinf(low) else "["
    right = ")" if math.isinf(high) else "]"
    return f"{left}{number.format(low)}, {number.format(high)}{right}"


class Validated:
    """Mixin for frozen dataclasses of quantities: validation, replace, TOML load/save."""

    error: ClassVar[type[ValidationError]] = ValidationError
    toml_table: ClassVar[str] = "values"
    kind: ClassVar[str] = "quantity"

    def __post_init__(self) -> None:
        for f_ in fields(self):
            self._check(f_, getattr(self, f_.name))
            object.__setattr__(self, f_.name, float(getattr(self, f_.name)))  # numpy scalars become floats

    @classmethod
    def defaults(cls):
        """The instance a TOML file's missing keys are taken from: every field at its default.

        Returns
        -------
        Validated
            An instance of the class.
        """
        return cls()

    @classmethod
    def describe(cls, name: str) -> str:
        """'name [unit], allowed [low, high]' for messages and docs.

        Parameters
        ----------
        name : str
            A field name.

        Returns
        -------
        str
            The field's name, unit and allowed range.
        """
        meta = {f_.name: f_ for f_ in fields(cls)}[name].metadata
        return f"{name} [{meta['unit']}], allowed {_interval(meta)}"

    @classmethod
    def _check(cls, f_: Any, value: Any) -> None:
        meta = f_.metadata
        if not is_number(value):
            raise cls.error(f"{cls.describe(f_.name)}: got {value!r}, which is not a number")
        if not math.isfinite(value):
            raise cls.error(f"{cls.describe(f_.name)}: got {value!r}, which is not finite")
        low_ok = value > meta["low"] if meta["low_open"] else value >= meta["low"]
        if not (low_ok and value <= meta["high"]):
            raise cls.error(f"{cls.describe(f_.name)}: got {value!r}, outside the allowed range")

    def to_dict(self) -> dict[str, float]:
        """All fields as a flat name -> value dict.

        Returns
        -------
        dict of str to float
            {field: value} in the field's unit.
        """
        return asdict(self)

    def replace(self, **changes: float):
        """A copy with some fields changed (validated); unknown names raise the class's error.

        Parameters
        ----------
        **changes : float
            New values by field name, in each field's unit.

        Returns
        -------
        Validated
            The changed copy (the same class).
        """
        known = {f_.name for f_ in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise self.error(f"unknown {self.kind}(s) {unknown}; known: {sorted(known)}")
        return _dataclass_replace(self, **changes)

    @classmethod
    def _toml_values(cls, path: Path) -> dict:
        """The name = value table of a TOML file ([<toml_table>] or the top level), or the class's error."""
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise cls.error(f"{path}: not valid TOML ({exc})") from exc
        except UnicodeDecodeError as exc:
            raise cls.error(f"{path}: not UTF-8 text (byte {exc.start}); TOML files are UTF-8") from exc
        except OSError as exc:
            raise cls.error(f"{path}: cannot read {cls.kind} file ({exc.strerror})") from exc
        values = data.get(cls.toml_table, data)
        tables = [k for k, v in values.items() if isinstance(v, dict)] if isinstance(values, dict) else []
        if not isinstance(values, dict) or tables:
            found = f", found [{tables[0]}]" if tables else ""
            raise cls.error(f"{path}: expected a [{cls.toml_table}] table of name = number{found}")
        if not values:
            raise cls.error(f"{path}: no {cls.kind}s in it; expected a [{cls.toml_table}] table of name = number "
                            "(leave the file out to use the defaults)")
        return values

    @classmethod
    def keys_in_toml(cls, path: str | Path) -> set[str]:
        """The names a TOML file sets, read as `from_toml` reads it.

        For rules like "a flag's default never overrides a value the file gave".

        Parameters
        ----------
        path : str or Path
            The TOML file.

        Returns
        -------
        set of str
            The field names the file sets.
        """
        return set(cls._toml_values(Path(path)))

    @classmethod
    def from_toml(cls, path: str | Path):
        """Load from a TOML file ([<toml_table>] table or top level); missing keys keep their defaults.

        Parameters
        ----------
        path : str or Path
            The TOML file.

        Returns
        -------
        Validated
            The loaded instance; an unreadable file or a bad value raises the class's error.
        """
        values = cls._toml_values(Path(path))
        try:
            return cls.defaults().replace(**values)
        except cls.error as exc:
            raise cls.error(f"{path}: {exc}") from None

    def to_toml(self, path: str | Path) -> None:
        """Write all fields to a TOML file as a [<toml_table>] table.

        Parameters
        ----------
        path : str or Path
            The file written (overwritten if it exists).
        """
        Path(path).write_text(tomli_w.dumps({self.toml_table: self.to_dict()}))
