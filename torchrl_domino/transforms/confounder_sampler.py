"""ConfounderSampler: draws the hidden confounders u of each episode (paper Sec. 3, Appendix C).

"For both the training and testing phase, we sample the confounders at the beginning of each episode.
During training, we randomly select a combination of confounders from a training set. At test time, we
evaluate each algorithm in unseen environments with confounders outside the training range."
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, GymWrapper, Transform

from domino_envs import ConfounderSpace, Setting
from torchrl_domino import keys
from torchrl_domino.transforms.setting_schedule import check_shard, check_split, shard_indices

__all__ = ["ConfounderSampler"]

# Mixed into every seed so the sampler's stream never equals the env's own reset-noise stream.
_SAMPLER_SALT = 0x0C0F0D


@dataclass
class _SettingStream:
    """The draws of one simulator: its env, its shard of an explicit list, its generator and cycle."""

    gym_env: Any
    shard: tuple[int, int] | None
    rng: np.random.Generator
    cycle: Iterator[int] | None = None
    env_rng_seen: np.random.Generator | None = None  # the env generator the last reseed came from


def _simulators(base: EnvBase) -> list[Any]:
    """The unwrapped domino gymnasium envs behind ``base``: itself (unbatched ``GymEnv``) or the copies
    of a ``SyncVectorEnv`` in ``AutoresetMode.DISABLED`` (``GymWrapper`` of batch ``[N]``)."""
    # a GymEnv forwards `unwrapped` to its gymnasium env (a batched env would forward it to workers)
    unwrapped = base.unwrapped if isinstance(base, GymWrapper) else None
    if base.batch_size == torch.Size([]):
        simulators = [unwrapped]
    elif (
        isinstance(unwrapped, gym.vector.SyncVectorEnv)
        and unwrapped.autoreset_mode == gym.vector.AutoresetMode.DISABLED
        and base.batch_size == torch.Size([unwrapped.num_envs])
    ):
        simulators = [copy.unwrapped for copy in unwrapped.envs]
    else:
        raise ValueError(
            f"ConfounderSampler needs an unbatched GymEnv or a GymWrapper of a gymnasium SyncVectorEnv "
            f"with autoreset_mode=DISABLED, got batch_size={tuple(base.batch_size)} over "
            f"{type(unwrapped).__name__}; in a ParallelEnv/SerialEnv put the sampler inside each worker's env"
        )
    if not all(hasattr(simulator, "confounder_space") for simulator in simulators):
        raise ValueError(
            f"ConfounderSampler needs a domino_envs environment, got {base!r}; use GymEnv('domino_envs/<id>')"
        )
    return simulators


def _copy_shards(shard: tuple[int, int] | None, copies: int) -> list[tuple[int, int] | None]:
    """Each copy's shard: the sampler's own for one simulator; copy ``i`` of ``N`` under the
    sampler's ``(k, K)`` (``None``: ``(0, 1)``) takes ``(k·N + i, K·N)``."""
    if copies == 1:
        return [shard]
    index, count = shard if shard is not None else (0, 1)
    return [(index * copies + i, count * copies) for i in range(copies)]


class ConfounderSampler(Transform):
    """Picks one confounder setting before each reset of a ``domino_envs`` env and applies it.

    Before the base env resets, the sampler chooses a setting and calls the env's
    ``set_confounders``; the new physics holds for the whole episode. Every step's tensordict then
    carries

    * ``confounders``: float32 ``[*batch, num_confounders]``, the values in ``confounder_space.names``
      order (the paper's u; never shown to a context encoder, but needed to group data by setting);
    * ``setting_id``: int64 ``[*batch]``, stable for a combination across runs and processes (train
      settings ``0..n_train-1``, then test settings; see ``ConfounderSpace.setting_id``).

    Args:
        split: ``"train"`` or ``"test"``: the split whose Cartesian product is sampled uniformly at
            random when ``settings`` is None. Switch it at run time with :meth:`set_split` (or
            :func:`switch_split` for batched envs) without rebuilding the env.
        settings: ``None`` (random settings of ``split``), one mapping (a fixed setting), or a
            sequence of mappings, cycled through in order, one per episode. Partial mappings are
            completed from the env's nominal setting.
        seed: mixed with the seed that reaches the env (``env.set_seed``). TorchRL seeds only the
            base env, so the sampler derives its generator from the env's seed: the sequence repeats
            with the same seed, and ``ParallelEnv``/``SerialEnv`` workers, which get distinct seeds,
            never draw the same sequence. Without an env seed, ``seed`` alone fixes the sequence.
        settings_shard: ``(index, count)``: of an explicit ``settings`` list, this sampler cycles only
            through ``settings[index::count]``. Give worker ``i`` of a ``ParallelEnv`` of ``W`` workers
            ``settings_shard=(i, W)``: one :func:`schedule_settings` call, which sends the same list to
            every worker, then gives each worker its own part, so no two workers run the same entry.
            ``None`` (the default) cycles through the whole list. Random sampling ignores it.
        confounders_key / setting_id_key: output keys.

    Public accessors, so that planners, scripts and docs never reach through ``env.base_env``:

    * :attr:`reward_fn`: the env's batched ``reward_fn(obs, action, next_obs)`` (what
      :class:`~torchrl_domino.planners.ContextCEMPlanner` scores imagined transitions with), or ``None``;
    * :attr:`done_fn`: the env's batched termination rule ``done_fn(next_obs)``, or ``None``;
    * :attr:`confounder_space`: the env's confounders (names, train/test sets, setting ids);
    * :attr:`gym_env`: the unwrapped gymnasium env itself (``confounders``, the setting in effect).

    They need the sampler attached to its env (``TransformedEnv(GymEnv(...), sampler)``), e.g.
    ``env.transform[0].reward_fn`` when the sampler comes first in a ``Compose``.

    The sampler must sit directly on the ``GymEnv`` of a ``domino_envs`` id, because it sets the physics
    of that simulator. That env is either unbatched, or a ``GymWrapper`` around a gymnasium
    ``SyncVectorEnv`` of ``N`` copies in ``AutoresetMode.DISABLED`` (see
    :func:`~torchrl_domino.training.envs.make_vector_env`): then the sampler keeps one stream per
    copy and, at a reset that names only some copies (``"_reset"``), draws a setting for exactly
    those, so copy ``i`` sees what a separate env seeded with the vector env's seed ``+ i`` would.
    With explicit ``settings`` copy ``i`` cycles through its own shard, ``(i, N)`` (combined with the
    sampler's ``settings_shard=(k, K)`` as ``(k·N + i, K·N)``). In a ``ParallelEnv`` put the sampler
    inside each worker's env::

        >>> def make_env():
        ...     return TransformedEnv(GymEnv("domino_envs/Pendulum-m-l-v0"), ConfounderSampler())
        >>> env = TransformedEnv(ParallelEnv(2, make_env), HistoryStack(10))
        >>> env.set_seed(0)
        >>> switch_split(env, "test")
    """

    def __init__(
        self,
        split: str = "train",
        settings: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
        seed: int | None = None,
        settings_shard: tuple[int, int] | None = None,
        confounders_key: str = keys.CONFOUNDERS,
        setting_id_key: str = keys.SETTING_ID,
    ) -> None:
        super().__init__(in_keys=[], out_keys=[confounders_key, setting_id_key])
        self.split = check_split(split)
        self.seed = seed
        self.settings_shard = check_shard(settings_shard)
        self.confounders_key = confounders_key
        self.setting_id_key = setting_id_key
        self._settings = self._as_setting_list(settings)
        self._streams: list[_SettingStream] | None = None  # one per simulator, once attached
        self._current: tuple[torch.Tensor, torch.Tensor] | None = None  # [*batch, n], [*batch]

    # -- public control -------------------------------------------------------------------------
    def set_split(self, split: str) -> None:
        """Draws random settings of ``split`` from the next reset on (dropping explicit settings)."""
        self.split = check_split(split)
        self._settings = None
        self._restart_cycles()

    def set_settings(self, settings: Mapping[str, float] | Sequence[Mapping[str, float]]) -> None:
        """Uses a fixed setting, or cycles through a list, from the next reset on."""
        settings_list = self._as_setting_list(settings)
        if self._streams is not None:
            settings_list = [self.confounder_space.validate(s) for s in settings_list or []]
        self._settings = settings_list
        self._restart_cycles()

    def _restart_cycles(self) -> None:
        for stream in self._streams or ():
            stream.cycle = None

    @property
    def gym_env(self) -> Any:
        """The unwrapped ``domino_envs`` gymnasium env whose physics this sampler sets (its
        ``confounders`` are the setting in effect; ``set_confounders`` changes it); of a vector env,
        the first copy's."""
        return self._env()

    @property
    def confounder_space(self) -> ConfounderSpace:
        """The env's confounders: names, train and test sets, setting ids."""
        return self._env().confounder_space

    @property
    def reward_fn(self) -> Callable[..., Any] | None:
        """The env's batched reward ``reward_fn(obs, action, next_obs)`` ``[..., d] -> [...]`` (``None``
        for an env without an exact one: ``domino_envs.make_confounded``'s default)."""
        return getattr(self._env(), "reward_fn", None)

    @property
    def done_fn(self) -> Callable[..., Any] | None:
        """The env's batched termination rule ``done_fn(next_obs)`` ``[..., o] -> [...]`` (or ``None``)."""
        return getattr(self._env(), "done_fn", None)

    @staticmethod
    def _as_setting_list(settings: Any) -> list[Mapping[str, float]] | None:
        if settings is None:
            return None
        if isinstance(settings, Mapping):
            return [settings]
        settings = list(settings)
        if not settings or not all(isinstance(s, Mapping) for s in settings):
            raise ValueError(
                "settings must be None, a mapping from confounder name to value, or a non-empty "
                f"list of such mappings; got {settings!r}"
            )
        return settings

    # -- the env behind the transform ------------------------------------------------------------
    def _env(self) -> Any:
        """The (first) unwrapped gymnasium env whose physics the sampler sets."""
        return self._attached_streams()[0].gym_env

    def _attached_streams(self) -> list[_SettingStream]:
        """One stream per simulator of the parent's base env (resolved once per parent)."""
        if self._streams is None:
            parent = self.parent
            if parent is None:
                raise RuntimeError("ConfounderSampler is not attached to an env yet")
            simulators = _simulators(parent.base_env)
            shards = _copy_shards(self.settings_shard, len(simulators))
            self._streams = [
                _SettingStream(gym_env, shard, np.random.default_rng(self._entropy(None)))
                for gym_env, shard in zip(simulators, shards, strict=True)
            ]
            if self._settings is not None:
                self._settings = [self.confounder_space.validate(s) for s in self._settings]
        return self._streams

    def set_container(self, container: Transform | EnvBase) -> None:
        super().set_container(container)
        self._streams, self._current = None, None  # a new env may have another batch size
        # Check the env and the settings as soon as the env is known, before any work starts.
        if self.parent is not None:
            self._attached_streams()

    def reset_parent(self) -> None:
        super().reset_parent()
        self._streams, self._current = None, None

    # -- seeding ---------------------------------------------------------------------------------
    def _entropy(self, env_seed: int | None) -> list[int] | None:
        parts = [p for p in (self.seed, env_seed) if p is not None]
        return [_SAMPLER_SALT, *[int(p) % 2**128 for p in parts]] if parts else None

    def _sync_seed(self, stream: _SettingStream) -> None:
        """Reseeds ``stream`` from its env when a seed has reached the env since the last reset.

        gymnasium builds a new ``np_random`` generator exactly when ``reset(seed=...)`` runs, so a
        changed generator object means the env was (re)seeded. The first time, an env that was never
        seeded (``_np_random`` still None) keeps the constructor-seeded stream.
        """
        gym_env = stream.gym_env
        never_seeded = getattr(gym_env, "_np_random", None) is None
        generator = gym_env.np_random  # creates one, as gymnasium's own reset would
        if generator is stream.env_rng_seen:
            return
        first_look = stream.env_rng_seen is None
        stream.env_rng_seen = generator
        if first_look and never_seeded:
            return
        env_seed = gym_env.np_random_seed
        stream.rng = np.random.default_rng(self._entropy(env_seed if env_seed >= 0 else None))
        stream.cycle = None

    # -- choosing a setting ----------------------------------------------------------------------
    def _next_setting(self, stream: _SettingStream) -> Setting:
        space: ConfounderSpace = stream.gym_env.confounder_space
        if self._settings is None:
            candidates = space.settings(self.split)
            return candidates[int(stream.rng.integers(len(candidates)))]
        if stream.cycle is None:
            stream.cycle = itertools.cycle(shard_indices(len(self._settings), stream.shard))
        return space.validate(self._settings[next(stream.cycle)])

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        streams = self._attached_streams()
        space = streams[0].gym_env.confounder_space
        device = self.parent.device
        batch = self.parent.base_env.batch_size  # [] or [N] (a vector env's copies)
        reset = tensordict.get("_reset", None) if tensordict is not None else None
        if self._current is None:
            self._current = (
                torch.zeros((*batch, len(space)), dtype=torch.float32, device=device),
                torch.zeros(batch, dtype=torch.int64, device=device),
            )
        if reset is None or not batch:
            resetting = range(len(streams))
        else:  # a partial reset of a vector env: only the named copies start an episode
            resetting = reset.reshape(len(streams), -1).any(-1).nonzero().flatten().tolist()
        vectors, ids = self._current  # written in place: every step gets clones (_write)
        for index in resetting:
            stream = streams[index]
            self._sync_seed(stream)
            setting = self._next_setting(stream)
            stream.gym_env.set_confounders(setting)
            row = (index,) if batch else ()
            vectors[row] = torch.tensor(space.as_vector(setting), dtype=torch.float32, device=device)
            ids[row] = space.setting_id(setting)
        return super()._reset_env_preprocess(tensordict)

    # -- writing the keys ------------------------------------------------------------------------
    def _write(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._current is None:
            raise RuntimeError("the env must be reset before it is stepped")
        confounders, setting_id = self._current
        # Clones: each step owns its entries, so an in-place edit downstream can't leak across steps.
        tensordict.set(self.confounders_key, confounders.clone())
        tensordict.set(self.setting_id_key, setting_id.clone())
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._write(tensordict_reset)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = observation_spec.shape
        device = observation_spec.device
        num_confounders = len(self._env().confounder_space)
        observation_spec[self.confounders_key] = Unbounded(
            shape=(*batch, num_confounders), dtype=torch.float32, device=device
        )
        observation_spec[self.setting_id_key] = Unbounded(shape=batch, dtype=torch.int64, device=device)
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("ConfounderSampler acts inside an env; it has no standalone forward")

    def __repr__(self) -> str:
        mode = "random" if self._settings is None else f"{len(self._settings)} setting(s)"
        return f"{type(self).__name__}(split={self.split!r}, mode={mode}, seed={self.seed})"
