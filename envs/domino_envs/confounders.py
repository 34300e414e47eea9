"""The confounder space of a multi-confounded environment (paper Sec. 5.1, Appendix C, Table 3).

A *confounder* is one hidden physical parameter of the dynamics (a mass scale, a damping scale, a push
force, a pole length, a crippled leg). A *setting* is one value per confounder, and the settings of a
split (``"train"`` or ``"test"``) are the Cartesian product of that split's value sets.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

SPLITS = ("train", "test")

Setting = dict[str, float]


@dataclass(frozen=True)
class Confounder:
    """One hidden parameter, with the paper's train and test value sets.

    Args:
        name: key used in settings, e.g. ``"mass"``.
        train: values drawn from during training.
        test: values held out for evaluation (disjoint from ``train`` in the paper).
        nominal: the value of the unmodified environment (1.0 for a scale).
        choices: for a discrete confounder (a leg or joint index) the allowed values; ``None`` for a
            positive real (a scale or a physical quantity).
        doc: one line for errors and docs.
    """

    name: str
    train: tuple[float, ...]
    test: tuple[float, ...]
    nominal: float
    choices: tuple[int, ...] | None = None
    doc: str = ""

    def validate(self, value: object) -> float:
        """Returns ``value`` as a float, or raises ``ValueError`` naming it and what is allowed."""
        if self.choices is not None:
            if _is_text_or_bool(value) or not _is_integral(value) or int(value) not in self.choices:
                raise ValueError(
                    f"{self.name}={value!r} is not allowed; choose one of {self.choices} ({self.doc})"
                )
            return float(int(value))
        try:
            if _is_text_or_bool(value):  # float() would accept "1.5" and True
                raise TypeError
            number = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ValueError(
                f"{self.name}={value!r} is not a number; expected a positive float ({self.doc})"
            ) from None
        if not math.isfinite(number) or number <= 0.0:
            raise ValueError(
                f"{self.name}={value!r} is not allowed; expected a finite value > 0 ({self.doc})"
            )
        return number


def _is_text_or_bool(value: object) -> bool:
    return isinstance(value, (str, bytes, bool))


def _is_integral(value: object) -> bool:
    try:
        return float(value) == int(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return False


@dataclass(frozen=True)
class ConfounderSpace:
    """The confounders of one environment, in a fixed order.

    Attributes:
        names: confounder names, in the order used by ``as_vector`` and the ``confounders`` key.
        train / test: name -> tuple of allowed values of that split (paper Table 3).
    """

    confounders: tuple[Confounder, ...]
    names: tuple[str, ...] = field(init=False)
    train: dict[str, tuple[float, ...]] = field(init=False)
    test: dict[str, tuple[float, ...]] = field(init=False)
    nominal: dict[str, float] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(c.name for c in self.confounders))
        object.__setattr__(self, "train", {c.name: tuple(c.train) for c in self.confounders})
        object.__setattr__(self, "test", {c.name: tuple(c.test) for c in self.confounders})
        object.__setattr__(self, "nominal", {c.name: c.nominal for c in self.confounders})
        # The lookup tables behind setting_id: train settings first, then test settings.
        lookup: dict[tuple[float, ...], int] = {}
        for split in SPLITS:
            for values in self._product(split):
                lookup.setdefault(values, len(lookup))
        object.__setattr__(self, "_lookup", lookup)

    def __len__(self) -> int:
        return len(self.confounders)

    def __getitem__(self, name: str) -> Confounder:
        for confounder in self.confounders:
            if confounder.name == name:
                return confounder
        raise KeyError(f"unknown confounder {name!r}; this env has {self.names}")

    def _product(self, split: str) -> list[tuple[float, ...]]:
        sets = self.split_sets(split)
        return [tuple(float(v) for v in values) for values in itertools.product(*sets.values())]

    def split_sets(self, split: str) -> dict[str, tuple[float, ...]]:
        """The value sets of ``split`` (``"train"`` or ``"test"``)."""
        if split == "train":
            return self.train
        if split == "test":
            return self.test
        raise ValueError(f"split={split!r} is not allowed; choose one of {SPLITS}")

    def settings(self, split: str) -> list[Setting]:
        """All settings of a split: the Cartesian product of its value sets, in ``names`` order."""
        return [dict(zip(self.names, values, strict=True)) for values in self._product(split)]

    def validate(self, mapping: Mapping[str, object], base: Mapping[str, float] | None = None) -> Setting:
        """Checks a (partial) mapping and completes it from ``base`` (default: the nominal setting).

        Raises:
            ValueError: for an unknown name or a value the confounder does not allow. The message
                names the value and what is allowed.
        """
        if not isinstance(mapping, Mapping):
            raise ValueError(f"confounders must be a mapping from {self.names} to values, got {mapping!r}")
        unknown = [name for name in mapping if name not in self.names]
        if unknown:
            raise ValueError(f"unknown confounder {unknown[0]!r}; this env has {self.names}")
        setting = dict(self.nominal if base is None else base)
        for name, value in mapping.items():
            setting[name] = self[name].validate(value)
        return {name: setting[name] for name in self.names}

    def as_vector(self, setting: Mapping[str, float]) -> list[float]:
        """The setting's values in ``names`` order."""
        return [float(setting[name]) for name in self.names]

    def setting_id(self, setting: Mapping[str, float]) -> int:
        """A stable integer id for a setting, the same in every run and process.

        Train settings get ``0 .. n_train-1`` and test settings ``n_train .. n_train+n_test-1``, in
        the order of ``settings(split)``. Any other setting (a user's probe) gets a 62-bit id derived
        from a hash of its values, at or above 2**32 so it never collides with the tables.
        """
        values = tuple(float(v) for v in self.as_vector(setting))
        known = self._lookup.get(values)  # type: ignore[attr-defined]
        if known is not None:
            return known
        digest = hashlib.blake2b(repr(values).encode(), digest_size=8).digest()
        return 2**32 + int.from_bytes(digest, "little") % (2**62 - 2**32)

    def split_of(self, setting: Mapping[str, float]) -> str | None:
        """``"train"`` or ``"test"`` if every value lies in that split's sets, else ``None``."""
        for split in SPLITS:
            sets = self.split_sets(split)
            if all(float(setting[name]) in sets[name] for name in self.names):
                return split
        return None


def scale(name: str, train: tuple[float, ...], test: tuple[float, ...], doc: str) -> Confounder:
    """A positive multiplicative scale whose nominal value is 1."""
    return Confounder(name=name, train=train, test=test, nominal=1.0, doc=doc)


# The MuJoCo sets of Table 3 shared by HalfCheetah, Ant and the crippled envs.
MUJOCO_TRAIN = (0.75, 0.85, 1.0, 1.15, 1.25)
MUJOCO_TEST = (0.40, 0.50, 1.50, 1.60)
