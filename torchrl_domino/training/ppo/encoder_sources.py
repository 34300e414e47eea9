"""Where PPO's context encoder comes from: a model-based run's checkpoint, a pre-training stage, or none.

Whatever the source, the encoder PPO sees is frozen (:func:`freeze`): Algorithm 2 trains the policy and
the critic only, with the encoder as a plug-and-play module.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torchrl.envs.utils import RandomPolicy
from tqdm import tqdm

from torchrl_domino.data import ContextBatchSampler, replay_buffer_of
from torchrl_domino.modules import ContextEncoder
from torchrl_domino.objectives import ContextModel
from torchrl_domino.objectives.from_config import build_context_model_from_config
from torchrl_domino.training.collection import (
    check_contrastive_collection,
    collect_steps,
    schedule_collection,
)
from torchrl_domino.training.context_updater import ContextModelUpdater
from torchrl_domino.training.envs import DominoEnvFactory, EnvInfo
from torchrl_domino.training.normalizers import fit_normalizers
from torchrl_domino.training.run.checkpoint import CheckpointError, load_checkpoint
from torchrl_domino.utils.checks import check_positive_ints


def encoder_source(cfg: DictConfig) -> str:
    """Where a recipe's context encoder comes from: ``pretrain`` (trained here: every model-based
    recipe, and PPO's pre-training), ``run`` (a finished model-based run's) or ``none``."""
    return cfg.encoder.get("source", "pretrain") if "_target_" not in cfg.encoder else "pretrain"


def freeze(module: nn.Module) -> nn.Module:
    """No gradients and eval mode: the module stays as it is during PPO."""
    for parameter in module.parameters():
        parameter.requires_grad_(False)
    return module.eval()


def load_encoder_from_run(run_dir: str | Path, info: EnvInfo) -> tuple[ContextEncoder, dict[str, Any]]:
    """The frozen context encoder of a model-based run in ``run_dir``.

    Raises ``ValueError`` when that run used another env or its encoder's shapes don't fit ``info``'s
    env, and :class:`CheckpointError` when ``run_dir`` holds no readable checkpoint.
    """
    run_dir = Path(run_dir).expanduser().resolve()
    config_path = run_dir / ".hydra" / "config.yaml"
    if not config_path.is_file():
        raise CheckpointError(f"encoder={run_dir}: no {config_path}; is it a model-based run directory?")
    state = load_checkpoint(run_dir)
    if state.get("kind") != "model_based":
        raise ValueError(f"encoder={run_dir} is a {state.get('kind')!r} run; it must be a model-based run")
    if state["env_id"] != info.env_id:
        raise ValueError(
            f"encoder={run_dir} was trained on {state['env_id']}; this recipe's env is {info.env_id}"
        )
    if "context_encoder" not in state["modules"]:
        raise ValueError(f"encoder={run_dir} is a {state['preset']!r} run, which has no context encoder")
    saved = OmegaConf.load(config_path)
    model = build_context_model_from_config(saved, info)
    try:
        model.context_encoder.load_state_dict(state["modules"]["context_encoder"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[0]
        raise ValueError(f"encoder={run_dir} does not fit {info.env_id}: {first}") from None
    source = {"source": "run", "run_dir": str(run_dir), "preset": state["preset"]}
    return freeze(model.context_encoder), source


class EncoderPretraining:
    """The pre-training stage of the model-free recipe: fit a preset's encoder (and its dynamics, which
    L_pred needs) on random-action episodes of the train settings, with Algorithm 1's update.

    Args:
        episodes: random episodes collected (under random train settings).
        epochs: passes over them, ``ceil(steps / batch_size)`` gradient steps each.
        lr, batch_size, num_negatives, future_len, episodes_per_setting, min_history: as in the
            model-based recipe (the episodes' settings are drawn without replacement).
    """

    def __init__(
        self,
        episodes: int = 20,
        epochs: int = 50,
        lr: float = 1e-3,
        batch_size: int = 128,
        num_negatives: int = 15,
        future_len: int = 5,
        episodes_per_setting: int = 1,
        min_history: int = 0,
    ) -> None:
        check_positive_ints(
            "pretrain.", episodes=episodes, epochs=epochs, episodes_per_setting=episodes_per_setting
        )
        self.episodes, self.epochs, self.lr = episodes, epochs, lr
        self.batch_size, self.num_negatives, self.future_len = batch_size, num_negatives, future_len
        self.episodes_per_setting = episodes_per_setting
        self.min_history = min_history

    def __call__(
        self, model: ContextModel, env_factory: DominoEnvFactory, seed: int = 0, progress: bool = True
    ) -> dict[str, float]:
        """Trains ``model`` in place, freezes its context encoder, returns the last losses."""
        if model.context_encoder is None:
            raise ValueError(
                f"loss={model.preset.name} has no context encoder; use encoder=none for plain PPO"
            )
        if not any(p.requires_grad for p in model.context_encoder.parameters()):
            return {}  # nothing to learn (the oracle): PPO reads the encoder as it is
        contrastive = model.loss.reads_episode_pairs
        if contrastive:
            check_contrastive_collection("pretrain.episodes", self.episodes, self.episodes_per_setting)
        env = env_factory.collection_env("train")
        env.set_seed(seed + 17)
        try:
            schedule_collection(
                env, env_factory.info().confounder_space, self.episodes, self.episodes_per_setting, seed
            )
            data = collect_steps(
                env,
                RandomPolicy(env.action_spec),
                self.episodes * env_factory.episode_len,
                env_factory.episode_len,
                description="pre-training: collecting",
                progress=progress,
            )
        finally:
            if not env.is_closed:
                env.close()
        fit_normalizers(model, data, env_factory.history_len)
        sampler = ContextBatchSampler(
            replay_buffer_of(data),
            history_len=env_factory.history_len,
            future_len=self.future_len,
            num_negatives=self.num_negatives,
            batch_size=self.batch_size,
            drop_short_trajectories=True,
            generator=torch.Generator().manual_seed(seed + 19),
            min_history=self.min_history,
            **model.loss.sampler_options,
        )
        updater = ContextModelUpdater(model, self.lr)
        steps = self.epochs * -(-data.numel() // self.batch_size)
        last: dict[str, float] = {}
        for _ in tqdm(range(steps), desc="pre-training the encoder", disable=not progress, leave=False):
            last = updater.step(sampler.sample(), where="encoder pre-training")
        freeze(model.context_encoder)
        return last


def frozen_encoder_from_config(
    cfg: DictConfig, env_factory: DominoEnvFactory, resuming: bool
) -> tuple[ContextEncoder | None, dict[str, Any]]:
    """PPO's context encoder and how it was obtained: a finished run's, pre-trained here (not again
    on resume: the checkpoint holds it), or none (plain PPO)."""
    info = env_factory.info()
    source = encoder_source(cfg)
    if source == "none":
        return None, {"source": "none"}
    if source == "run":
        return load_encoder_from_run(cfg.encoder.run_dir, info)
    if source != "pretrain":
        raise ValueError(
            f"encoder.source={source!r} is not allowed; choose one of run, none (or encoder=mlp)"
        )
    model = build_context_model_from_config(cfg, info)
    if model.context_encoder is None:
        raise ValueError(f"loss={model.preset.name} has no context encoder; use encoder=none for plain PPO")
    info = {"source": "pretrain", "preset": model.preset.name}
    if not resuming:  # a resumed run's checkpoint holds the encoder and the time it took
        start = time.perf_counter()
        instantiate(cfg.pretrain)(model, env_factory, seed=cfg.seed, progress=cfg.progress)
        info["seconds"] = time.perf_counter() - start
    return freeze(model.context_encoder), info
