"""Argument checks shared by constructors, so every part words its one-line errors the same way."""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any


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


def check_positive_floats(prefix: str = "", **values: object) -> None:
    """Raises ``ValueError("<prefix><name>=<value> must be a number > 0")`` for the first value that is
    not a positive number (temperatures, learning rates, variances): the float twin of
    :func:`check_positive_ints`.

    Example:
        >>> check_positive_floats("planner.", init_var=0.0)
        Traceback (most recent call last):
        ...
        ValueError: planner.init_var=0.0 must be a number > 0
    """
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise ValueError(f"{prefix}{name}={value!r} must be a number > 0")


def check_non_negative(prefix: str = "", **values: object) -> None:
    """Raises ``ValueError("<prefix><name>=<value> must be a number >= 0")`` for the first value that is
    not a number ``>= 0`` (the loss terms' weights: 0 turns a term off, a negative one would maximise it).

    Example:
        >>> check_non_negative(infonce_weight=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: infonce_weight=-1.0 must be a number >= 0
    """
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
            raise ValueError(f"{prefix}{name}={value!r} must be a number >= 0")


def check_fractions(prefix: str = "", **values: object) -> None:
    """Raises ``ValueError("<prefix><name>=<value> must be a number in [0, 1]")`` for the first value
    outside ``[0, 1]`` (discounts, GAE's λ, Polyak rates).

    Example:
        >>> check_fractions("algo.", gamma=0.99, lmbda=1.5)
        Traceback (most recent call last):
        ...
        ValueError: algo.lmbda=1.5 must be a number in [0, 1]
    """
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
            raise ValueError(f"{prefix}{name}={value!r} must be a number in [0, 1]")


def defaults_of(function: Callable, check: Callable, keywords: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments ``check`` takes, as a call ``function(**keywords)`` would see them: ``keywords``'
    values, ``function``'s defaults for the rest. Lets a builder check a constructor's values before the
    expensive work that precedes the call (a Hydra partial holds ``keywords``)."""
    bound = inspect.signature(function).bind_partial(**keywords)
    bound.apply_defaults()
    return {name: bound.arguments[name] for name in inspect.signature(check).parameters}
