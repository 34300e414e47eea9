"""The OmegaConf resolvers the recipes call (``${domino_...:...}``), registered by
:func:`register_resolvers`; no trainer is imported, so composing a config builds none.

The paper's PPO budget (``algo_budget/ppo_paper.yaml``, ``pearl_paper.yaml``) and the registered episode
length (``algo/ppo.yaml``) per env, ``budget=official``'s per-env rows (:mod:`.official_budget`, the
official code's ``config.py``) and ``env/mujoco.yaml``'s confounded gymnasium MuJoCo id.
"""

from __future__ import annotations

from omegaconf import OmegaConf

from torchrl_domino.training.config.official_budget import official_episode_len, official_mass_scales
from torchrl_domino.training.envs import confounded_env_id, registered_episode_len

# The paper's model-free budgets (App. D.2): 0.5M steps on CartPole and Pendulum, 5M on the MuJoCo envs.
PAPER_PPO_FRAMES = {
    "domino_envs/CartPoleSwingUp-f-l-v0": 500_000,
    "domino_envs/Pendulum-m-l-v0": 500_000,
}
MUJOCO_PPO_FRAMES = 5_000_000


def paper_ppo_frames(env_id: str) -> int:
    """The paper's PPO budget for ``env_id`` (an OmegaConf resolver, ``${domino_paper_ppo_frames:...}``)."""
    return PAPER_PPO_FRAMES.get(env_id, MUJOCO_PPO_FRAMES)


def register_resolvers() -> None:
    """Registers every ``domino_*`` resolver with OmegaConf (again: the same functions, replaced)."""
    # Recipes read the paper's PPO budget (algo_budget/ppo_paper.yaml) and the registered episode length
    # (algo/ppo.yaml) per env through these resolvers.
    OmegaConf.register_new_resolver("domino_paper_ppo_frames", paper_ppo_frames, replace=True)
    OmegaConf.register_new_resolver("domino_registered_episode_len", registered_episode_len, replace=True)
    # budget=official's per-env episode length (training/config/official_budget.py: the official code's
    # config.py)
    OmegaConf.register_new_resolver("domino_official_episode_len", official_episode_len, replace=True)
    OmegaConf.register_new_resolver("domino_official_mass_scales", official_mass_scales, replace=True)
    # env/mujoco.yaml's env_id: registers the confounded gymnasium MuJoCo env of env.gym_id, env.train and
    # env.test, and gives its id, so everything that reads ${env.env_id} finds it registered.
    OmegaConf.register_new_resolver("domino_confounded_env_id", confounded_env_id, replace=True)
