"""Formats the reports share: a number that prints as zero has no sign, and a list reads as prose."""
from __future__ import annotations

__all__ = ["listing", "number"]


def number(value: float, spec: str = "g") -> str:
    """A number in a format spec, a value that prints as zero ("-0", "+0.00") without its sign.

    Parameters
    ----------
    value : float
        The number.
    spec : str
        Its format spec (`format`), e.g. "+g", ".2f".

    Returns
    -------
    str
        The formatted number.
    """
    text = format(value, spec)
    if text[:1] in ("+", "-") and float(text) == 0.0:
        return text[1:]
    return text


def listing(items) -> str:
    """Items in prose: "a", "a and b", "a, b and c".

    Parameters
    ----------
    items : iterable of str
        The items, in their order.

    Returns
    -------
    str
        The list ("" if empty).
    """
    items = [str(item) for item in items]
    if len(items) < 2:
        return "".join(items)
    return f"{', '.join(items[:-1])} and {items[-1]}"
