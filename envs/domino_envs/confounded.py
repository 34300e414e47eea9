"""The confounder API that every domino env shares: ``confounder_space``, ``confounders``,
``set_confounders`` and a ``reset`` that applies a pending setting before the state reset."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from domino_envs.confounders import ConfounderSpace, Setting


class Confounded:
    """Mixin put before a ``gymnasium.Env`` subclass in the bases.

    Subclasses set ``confounder_space``, call ``_init_confounders()`` once the simulator exists, and
    implement ``_apply(setting)``, which makes a validated, complete setting take physical effect.
    """

    confounder_space: ClassVar[ConfounderSpace]

    def _init_confounders(self) -> None:
        self._confounders: Setting = dict(self.confounder_space.nominal)
        self._pending: Setting | None = None

    @property
    def confounders(self) -> Setting:
        """The setting in effect now (a pending ``set_confounders`` shows after the next reset)."""
        return dict(self._confounders)

    def set_confounders(self, mapping: Mapping[str, object]) -> None:
        """Validates ``mapping`` and applies it from the next reset on.

        A partial mapping is completed from the pending setting if there is one, else from the
        current setting, so partial updates before a reset accumulate. Values outside both the train
        and test sets are allowed when valid, so users can probe other settings.

        Raises:
            ValueError: for an unknown name, a non-positive or non-finite scale, or an index outside
                the env's legs or joints; the message names the value and what is allowed.
        """
        base = self._confounders if self._pending is None else self._pending
        self._pending = self.confounder_space.validate(mapping, base=base)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """gymnasium ``reset``; ``options={"confounders": {...}}`` sets this episode's setting."""
        if options and "confounders" in options:
            options = dict(options)
            self.set_confounders(options.pop("confounders"))
        if self._pending is not None:
            self._apply(self._pending)
            self._confounders = self._pending
            self._pending = None
        return super().reset(seed=seed, options=options or None)  # type: ignore[misc]

    def _apply(self, setting: Setting) -> None:
        raise NotImplementedError
