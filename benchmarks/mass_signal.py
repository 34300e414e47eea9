"""How much does Pendulum's mass matter to a one-step prediction over the train settings?

gymnasium's Pendulum steps ``θ̇' = θ̇ + (3g/(2l)·sin θ + 3/(m·l²)·u)·dt``. A model that knows the length
but takes the mass at its mean over the train grid misses ``3u·dt/l² · (1/m − mean(1/m))``. This script
measures that residual on the random-action train data of ``benchmarks/identifiability.py`` and prints
it beside the variance of ``Δθ̇``, and as the 1-step MSE it adds (averaged over the observation's three
dimensions, as the benchmark reports MSE), for the train and the test settings:

    python benchmarks/mass_signal.py
"""

from __future__ import annotations

from tensordict import TensorDictBase

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.analysis.probing import collect_random_episodes
from torchrl_domino.utils.machine import machine_header

ENV_ID = "domino_envs/Pendulum-m-l-v0"
DT, MAX_TORQUE = 0.05, 2.0  # gymnasium's Pendulum-v1


def episodes(split: str) -> TensorDictBase:
    return collect_random_episodes(ENV_ID, 120, 100, split=split, seed=0, episodes_per_setting=2)


def mass_residual(data: TensorDictBase, inverse_mass: float) -> tuple[float, float]:
    """(Var Δθ̇, the mean square of the mass-only residual) on ``data``, for a model that takes
    ``1/m`` at ``inverse_mass``."""
    torque = data["action"][:, 0].double().clamp(-MAX_TORQUE, MAX_TORQUE)
    mass, length = data["confounders"].double().unbind(-1)
    speed_change = (data["next", "observation"][:, 2] - data["observation"][:, 2]).double()
    residual = 3 * torque * DT / length**2 * (1 / mass - inverse_mass)
    return float(speed_change.var()), float(residual.pow(2).mean())


def main() -> None:
    print(machine_header())
    data = {split: episodes(split) for split in ("train", "test")}
    train_inverse_mass = float((1 / data["train"]["confounders"][:, 0].double()).mean())
    for split, steps in data.items():
        variance, square = mass_residual(steps, train_inverse_mass)
        print(
            f"{split}: Var Δθ̇ = {variance:.4f}, mass-only residual² = {square:.2e} "
            f"({square / variance:.2%} of it), 1-step MSE it adds = {square / 3:.2e}"
        )


if __name__ == "__main__":
    main()
