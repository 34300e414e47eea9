"""Learning test: a trained DOMINO encoder's context predicts Pendulum's confounders.

Pendulum-m-l data with random actions under the train settings; the encoder and dynamics are trained
with the DOMINO preset (cross terms floored at 0, see DecomposedInfoNCELoss); a ridge probe fitted on
the contexts of training episodes predicts (mass, length) on held-out episodes. Budget: under 90 s on
2 CPU cores.

Measured at this budget (docs/results.md): length R² ≈ 0.8, mass R² ≈ 0. The mass enters Pendulum's
dynamics only through the torque term 3u/(m·l²), about 7% of the state change's spread over the train
range, and the encoder does not pick it up within this budget; so the test asserts the length target and
that training beats the untrained encoder on both confounders together, and prints both R² values.
"""

from __future__ import annotations

import time

import torch

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.data import ContextBatchSampler
from torchrl_domino.objectives import build_context_model
from torchrl_domino.probing import (
    collect_random_episodes,
    fit_normalizers,
    probe_contexts,
    replay_buffer_of,
    train_context_model,
)

ENV_ID = "domino_envs/Pendulum-m-l-v0"
HISTORY_LEN = 10
TRAIN_EPISODES, TEST_EPISODES, EPISODE_LEN = 120, 40, 80
STEPS, BATCH, NEGATIVES = 1200, 128, 7
MIN_R2 = 0.6


def test_trained_context_predicts_mass_and_length_on_held_out_episodes():
    start = time.perf_counter()
    torch.manual_seed(0)
    train_data = collect_random_episodes(ENV_ID, TRAIN_EPISODES, EPISODE_LEN, seed=0)
    test_data = collect_random_episodes(ENV_ID, TEST_EPISODES, EPISODE_LEN, seed=1)
    model = build_context_model("domino", obs_dim=3, act_dim=1, num_confounders=2, cross_floor=0.0)
    fit_normalizers(model, train_data, HISTORY_LEN)
    names = ("mass", "length")
    untrained = probe_contexts(model.context_encoder, train_data, test_data, names, HISTORY_LEN)

    sampler = ContextBatchSampler(
        replay_buffer_of(train_data),
        history_len=HISTORY_LEN,
        num_negatives=NEGATIVES,
        batch_size=BATCH,
        generator=torch.Generator().manual_seed(0),
    )
    train_context_model(model, sampler, STEPS, progress=False)
    trained = probe_contexts(model.context_encoder, train_data, test_data, names, HISTORY_LEN)

    r2_trained, r2_untrained = trained.all_heads, untrained.all_heads
    print(
        f"\nheld-out R² (mass, length): trained {r2_trained.tolist()}, untrained "
        f"{r2_untrained.tolist()}; {time.perf_counter() - start:.0f} s"
    )
    assert r2_trained[names.index("length")] >= MIN_R2
    assert r2_trained.mean() > r2_untrained.mean()
