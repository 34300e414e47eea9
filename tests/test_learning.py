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

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.probing import collect_random_episodes, train_and_probe

ENV_ID = "domino_envs/Pendulum-m-l-v0"
NAMES = ("mass", "length")
TRAIN_EPISODES, TEST_EPISODES, EPISODE_LEN = 120, 40, 80
STEPS = 1200
MIN_R2 = 0.6


def test_trained_context_predicts_length_on_held_out_episodes():
    start = time.perf_counter()
    train_data = collect_random_episodes(ENV_ID, TRAIN_EPISODES, EPISODE_LEN, seed=0)
    test_data = collect_random_episodes(ENV_ID, TEST_EPISODES, EPISODE_LEN, seed=1)
    result = train_and_probe(
        train_data,
        test_data,
        NAMES,
        obs_dim=3,
        act_dim=1,
        steps=STEPS,
        progress=False,
        cross_estimator="floor",
    )
    trained, untrained = result.trained.all_heads, result.untrained.all_heads
    print(
        f"\nheld-out R² (mass, length): trained {trained.tolist()}, untrained {untrained.tolist()}; "
        f"{time.perf_counter() - start:.0f} s"
    )
    assert trained[NAMES.index("length")] >= MIN_R2
    assert trained.mean() > untrained.mean()
