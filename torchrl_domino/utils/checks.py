"""Argument checks shared by constructors, so every part words its one-line errors the same way."""

from __future__ import annotations


def check_positive_ints(
    prefix: str = "", *, or_none: str | None = None, error: type[ValueError] = ValueError, **values: object
) -> None:
    """Raises ``ValueError("<prefix><name>=<value> must be a positive int")`` for the first bad value.

    The one positive-int check of the package: every count a constructor, trainer or CLI takes goes
    through it, so every part words the error the same way. ``bool`` is refused too: ``True`` is an
    ``int`` to Python but never a count a user meant.

    Args:
        prefix: put before each name (``"algo."`` for a config group, ``"--"`` for a CLI option).
        or_none: when given, ``None`` is accepted as well, and the message ends with this text
            (e.g. ``"or null (all settings)"``), which says what ``None`` means.
        error: the ``ValueError`` subclass to raise (the analysis CLI's ``AnalysisError``).
        values: ``name=value`` pairs, checked in order.

    Example:
        >>> check_positive_ints("algo.", epochs=8, minibatches=0)
        Traceback (most recent call last):
        ...
        ValueError: algo.minibatches=0 must be a positive int
        >>> check_positive_ints(or_none="or null (all settings)", max_settings=None)
    """
    for name, value in values.items():
        if value is None and or_none is not None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            tail = "" if or_none is None else f" {or_none}"
            raise error(f"{prefix}{name}={value!r} must be a positive int{tail}")
