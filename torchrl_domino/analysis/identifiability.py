"""What does each method's context know about the confounders, and what is it worth on unseen settings?

The runs of ``benchmarks/identifiability.py`` as library code: the planned runs and their variants, one
run (train the preset's encoder and dynamics on random-action episodes of train settings, probe its
context, score its predictions on test settings), and the report and summary lines of the results.
"""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from statistics import fmean as mean
from typing import NamedTuple

import torch
from tensordict import TensorDictBase

import torchrl_domino  # noqa: F401  (registers the envs)
from torchrl_domino.analysis.probing import (
    collect_random_episodes,
    context_sampler,
    episode_contexts,
    mlp_predict,
    per_head_r2,
    r2_scores,
    ridge_r2,
    train_context_model,
    train_supervised_encoder,
    with_history,
)
from torchrl_domino.modules import ContextEncoder, OracleContextEncoder
from torchrl_domino.objectives import ContextModel, build_context_model
from torchrl_domino.objectives.cross_estimators import check_cross_estimator
from torchrl_domino.objectives.infonce import check_negatives
from torchrl_domino.planners import ContextCEMPlanner
from torchrl_domino.training import fit_normalizers
from torchrl_domino.training.config.checks import compose_config
from torchrl_domino.training.envs import env_info
from torchrl_domino.training.evaluation import prediction_errors
from torchrl_domino.training.run.provenance import PACKAGE_DIR, source_commit

RESULTS = PACKAGE_DIR.parent / "results" / "identifiability"  # in the checkout


DEFAULT_ENVS = ("pendulum_m_l", "cartpole_swingup_f_l", "halfcheetah_m_d", "crippled_halfcheetah_m_d")


METHODS = (
    "domino",
    "domino_factored",
    "domino_paper",
    "domino_club",
    "mino",
    "tmcl",
    "cadm",
    "oracle",
    "none",
    "untrained",
    "supervised",
)


CATEGORICAL = ("crippled_leg", "crippled_joint")


DEFAULT_ENCODER = "set"  # the recipes' (torchrl_domino/recipes/config.yaml)


HISTORY_LEN, HORIZON = 10, 5  # the paper's H_past, and the open-loop horizon of the multi-step MSE


CONTRASTIVE = ("domino", "domino_factored", "domino_paper", "domino_club", "mino")


TRAINED = (*CONTRASTIVE, "tmcl", "cadm")  # through ContextModelUpdater and the batch sampler


EPISODES_PER_SETTING = 2  # of the train data, as the recipes collect: same-setting positives exist


# --variants: which methods each option means something for (none and oracle take none of them).
# The data's episodes_per_setting, the sampler's min_history and num_negatives, the encoder's history_len,
# the rest the loss's.
VARIANT_OPTIONS = {
    "episodes_per_setting": (*TRAINED, "supervised"),
    "min_history": TRAINED,
    "num_negatives": CONTRASTIVE,
    "history_len": (*TRAINED, "untrained", "supervised"),
    "infonce_weight": CONTRASTIVE,
    "prediction_weight": CONTRASTIVE,
    "context_temperature": CONTRASTIVE,
    "trajectory_temperature": CONTRASTIVE,
    "negatives": CONTRASTIVE,
    "cross_estimator": CONTRASTIVE,
    "cross_weight": CONTRASTIVE,
}


# options whose value is a name, checked by the loss's own check
WORD_OPTIONS = {"negatives": check_negatives, "cross_estimator": check_cross_estimator}


class Run(NamedTuple):
    env: str
    method: str
    encoder: str
    steps: int
    seed: int
    variant: dict[str, float | str]


@dataclass(frozen=True)
class Budget:
    train_episodes: int
    eval_episodes: int
    episode_len: int


def env_id_of(recipe_env: str) -> str:
    return compose_config([f"env={recipe_env}", "logger=none"]).env.env_id


def collect(
    env_id: str, budget: Budget, seed: int, episodes_per_setting: int = EPISODES_PER_SETTING
) -> dict[str, TensorDictBase]:
    """Train episodes (``episodes_per_setting`` per drawn setting), held-out train-setting and
    test-setting episodes."""
    return {
        "train": collect_random_episodes(
            env_id,
            budget.train_episodes,
            budget.episode_len,
            seed=seed,
            episodes_per_setting=episodes_per_setting,
        ),
        "held_out": collect_random_episodes(env_id, budget.eval_episodes, budget.episode_len, seed=seed + 1),
        "test": collect_random_episodes(
            env_id, budget.eval_episodes, budget.episode_len, split="test", seed=seed + 2
        ),
    }


def parse_variant(text: str) -> dict[str, float | str]:
    """``"infonce_weight=0.3,history_len=30"`` -> ``{"history_len": 30, "infonce_weight": 0.3}``; ``""``
    is the preset's defaults; ``negatives=in_batch`` keeps its word."""
    variant: dict[str, float | str] = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        if key not in VARIANT_OPTIONS:
            allowed = ", ".join(VARIANT_OPTIONS)
            raise SystemExit(f"error: --variants option {key!r} is not allowed; choose from {allowed}")
        if key in WORD_OPTIONS:
            try:
                variant[key] = WORD_OPTIONS[key](value)
            except ValueError as error:
                raise SystemExit(f"error: --variants {item!r}: {error}") from None
            continue
        try:
            variant[key] = float(value) if key.endswith(("weight", "temperature")) else int(value)
        except ValueError:
            raise SystemExit(f"error: --variants {item!r} needs a number after '='") from None
    return dict(sorted(variant.items()))


def variant_name(variant: dict[str, float | str]) -> str:
    return ",".join(
        f"{key}={value if isinstance(value, str) else format(value, 'g')}" for key, value in variant.items()
    )


def applies(variant: dict[str, float | str], method: str) -> bool:
    return all(method in VARIANT_OPTIONS[key] for key in variant)


def build(method: str, encoder: str, env_id: str, variant: dict[str, float | str]) -> ContextModel:
    info = env_info(env_id)
    history_len = int(variant.get("history_len", HISTORY_LEN))
    not_loss = ("history_len", "min_history", "episodes_per_setting", "num_negatives")
    loss_options = {key: value for key, value in variant.items() if key not in not_loss}
    names = info.confounder_space.names
    preset = {"domino_paper": "domino", "domino_club": "domino", "untrained": "domino", "supervised": "cadm"}
    preset = preset.get(method, method)
    kwargs = {"cross_estimator": method.split("_")[1]} if method in ("domino_paper", "domino_club") else {}
    factory = partial(ContextEncoder, history_len=history_len, context_dim=10, architecture=encoder)
    if method == "oracle":
        factory = partial(OracleContextEncoder, env_id=env_id)
    if method == "supervised":  # one context vector holding the predicted (standardised) confounders
        factory = partial(
            ContextEncoder, history_len=history_len, context_dim=len(names), architecture=encoder
        )
    return build_context_model(
        preset,
        info.obs_dim,
        info.act_dim,
        len(names),
        history_len,
        encoder_factory=factory,
        **kwargs,
        **loss_options,
    )


def train(
    method: str,
    model: ContextModel,
    data: TensorDictBase,
    steps: int,
    seed: int,
    history_len: int,
    min_history: int = 0,
    num_negatives: int = 15,
) -> dict[str, float]:
    fit_normalizers(model, data, history_len)
    if method == "untrained":
        return {}
    if method == "supervised":
        return train_supervised_encoder(model.context_encoder, data, steps, seed, history_len)
    sampler = context_sampler(
        model, data, history_len, num_negatives, batch_size=128, seed=seed, min_history=min_history
    )
    return train_context_model(model, sampler, steps, progress=False)


def probe_scores(
    model: ContextModel, data: dict[str, TensorDictBase], names: tuple[str, ...], history_len: int
) -> dict:
    """Ridge and MLP probe scores per confounder, on held-out train-setting and on test-setting episodes,
    and the per-head ridge matrix (held-out train settings)."""
    train_c, train_y, _ = episode_contexts(model.context_encoder, data["train"], history_len)
    scores: dict = {"ridge": {}, "mlp": {}, "accuracy": {}}
    for split in ("held_out", "test"):
        test_c, test_y, _ = episode_contexts(model.context_encoder, data[split], history_len)
        ridge = ridge_r2(train_c.flatten(1), train_y, test_c.flatten(1), test_y)
        for i, name in enumerate(names):
            if name in CATEGORICAL:
                if split == "held_out":
                    classes = mlp_predict(train_c.flatten(1), train_y[:, i], test_c.flatten(1), True)
                    scores["accuracy"][name] = float((classes == test_y[:, i]).float().mean())
                continue
            scores["ridge"].setdefault(name, {})[split] = float(ridge[i])
            predicted = mlp_predict(train_c.flatten(1), train_y[:, i], test_c.flatten(1), False)
            mlp_r2 = r2_scores(predicted[:, None], test_y[:, i, None])[0]
            scores["mlp"].setdefault(name, {})[split] = float(mlp_r2)
        if split == "held_out" and train_c.shape[1] > 1:
            matrix = per_head_r2(train_c, train_y, test_c, test_y).tolist()
            scores["per_head"] = matrix
            scores["disentanglement"] = {
                name: (lambda col: col[0] - col[1])(sorted((row[i] for row in matrix), reverse=True))
                for i, name in enumerate(names)
                if name not in CATEGORICAL
            }
    return scores


@torch.no_grad()
def test_prediction_errors(
    model: ContextModel, env_id: str, data: TensorDictBase, episode_len: int, history_len: int
) -> dict:
    """1- and 5-step MSE on test-setting episodes, for steps t < H (masked histories) and t ≥ H."""
    info = env_info(env_id)
    rollout = with_history(data, history_len).reshape(-1, episode_len)
    planner = ContextCEMPlanner(  # only for its adaptive head selection, as the recipes evaluate
        model.dynamics,
        info.reward_fn,
        torch.tensor(info.action_low),
        torch.tensor(info.action_high),
        context_encoder=model.context_encoder,
        generator=torch.Generator().manual_seed(0),
    )
    selector = planner.select_heads if model.dynamics.num_heads > 1 else None
    time_index = torch.arange(episode_len).expand(rollout.shape)
    out = {}
    for part, one_step_valid, multi_valid in (
        ("start", time_index < history_len, time_index < history_len + HORIZON - 1),
        ("rest", time_index >= history_len, time_index >= history_len + HORIZON - 1),
    ):
        one, _ = prediction_errors(
            model.dynamics, model.context_encoder, rollout, one_step_valid, HORIZON, selector
        )
        _, multi = prediction_errors(
            model.dynamics, model.context_encoder, rollout, multi_valid, HORIZON, selector
        )
        out[part] = {"one_step_mse": float(one.mean()), "multi_step_mse": float(multi.mean())}
    return out


def run_one(run: Run, budget: Budget, data: dict) -> dict:
    env, method, encoder, steps, seed, variant = run
    env_id = env_id_of(env)
    names = env_info(env_id).confounder_space.names
    history_len = int(variant.get("history_len", HISTORY_LEN))
    torch.manual_seed(seed)
    start = time.perf_counter()
    model = build(method, encoder, env_id, variant)
    min_history = int(variant.get("min_history", 0))
    num_negatives = int(variant.get("num_negatives", 15))
    last = train(method, model, data["train"], steps, seed, history_len, min_history, num_negatives)
    result = {
        "env": env,
        "method": method,
        "encoder": "oracle" if method == "oracle" else ("none" if method == "none" else encoder),
        "steps": steps,
        "seed": seed,
        "variant": variant,
        "budget": budget.__dict__,
        "commit": source_commit(),
        "last_losses": last,
    }
    if method not in ("untrained", "supervised"):  # their dynamics are not trained
        result["prediction"] = test_prediction_errors(
            model, env_id, data["test"], budget.episode_len, history_len
        )
    if model.context_encoder is not None:
        result["probes"] = probe_scores(model, data, names, history_len)
    result["seconds"] = time.perf_counter() - start
    return result


def result_path(root: Path, run: Run) -> Path:
    env, method, encoder, steps, seed, variant = run
    suffix = f"-{variant_name(variant)}" if variant else ""
    return root / env / f"{method}-{encoder}-{steps}{suffix}" / f"seed{seed}.json"


def planned_runs(args) -> list[Run]:
    runs = []
    for env in args.envs:
        for seed in args.seeds:
            for method in args.methods:
                encoders = [method] if method in ("oracle", "none") else args.encoders  # no choice to make
                for encoder in encoders:
                    for steps in [0] if method in ("untrained",) else args.steps:
                        for variant in args.variants:
                            if applies(variant, method):
                                runs.append(Run(env, method, encoder, steps, seed, variant))
    return runs


def best_r2(result: dict, name: str, split: str) -> float:
    probes = result.get("probes", {})
    values = [probes.get(kind, {}).get(name, {}).get(split, -math.inf) for kind in ("ridge", "mlp")]
    return max(values)


def report(results: list[dict]) -> list[str]:
    """The tables (markdown) and the two summary lines, from finished runs."""
    lines = []
    for env in dict.fromkeys(r["env"] for r in results):
        rows = [r for r in results if r["env"] == env]
        names = env_info(env_id_of(env)).confounder_space.names
        lines += [f"\n### {env}", ""]
        header = ["method", "encoder", "steps", "seeds"]
        header += [f"{n} R² train / test" for n in names if n not in CATEGORICAL]
        header += [f"{n} accuracy" for n in names if n in CATEGORICAL]
        header += ["test 1-step (t<H / t≥H)", "test 5-step (t<H / t≥H)", "‖∇_φ L_NCE‖ / ‖∇_φ L_pred‖"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            variant = variant_name(r.get("variant", {}))
            groups.setdefault((r["method"], variant, r["encoder"], r["steps"]), []).append(r)
        for (method, variant, encoder, steps), runs in groups.items():
            cells = [f"{method} ({variant})" if variant else method, encoder, str(steps), str(len(runs))]
            for name in names:
                if name in CATEGORICAL:
                    values = [r.get("probes", {}).get("accuracy", {}).get(name, math.nan) for r in runs]
                    cells.append("—" if "probes" not in runs[0] else f"{sum(values) / len(values):.2f}")
                else:
                    train_r2 = sum(best_r2(r, name, "held_out") for r in runs) / len(runs)
                    test_r2 = sum(best_r2(r, name, "test") for r in runs) / len(runs)
                    cells.append("—" if "probes" not in runs[0] else f"{train_r2:.2f} / {test_r2:.2f}")
            for metric in ("one_step_mse", "multi_step_mse"):
                if "prediction" not in runs[0]:
                    cells.append("—")
                    continue
                start = sum(r["prediction"]["start"][metric] for r in runs) / len(runs)
                rest = sum(r["prediction"]["rest"][metric] for r in runs) / len(runs)
                cells.append(f"{start:.4g} / {rest:.4g}")
            cells.append(gradient_balance(runs))
            lines.append("| " + " | ".join(cells) + " |")
        matrices = [r for r in rows if "per_head" in r.get("probes", {}) and r["method"].startswith("domino")]
        for r in matrices:
            variant = variant_name(r.get("variant", {}))
            lines.append(
                f"\nper-head ridge R² ({r['method']}, {variant + ', ' if variant else ''}{r['encoder']}, "
                f"{r['steps']} steps, seed {r['seed']}; "
                f"rows: heads, columns: {', '.join(names)}): "
                + "; ".join(" ".join(f"{v:.2f}" for v in row) for row in r["probes"]["per_head"])
                + f"; disentanglement {r['probes']['disentanglement']}"
            )
    lines += summary_lines(results)
    return lines


def spread(values: list[float], digits: str = ".2f") -> str:
    """``mean ± std`` over seeds (the sample std), the mean alone for one seed."""
    if len(values) == 1:
        return f"{values[0]:{digits}}"
    return f"{mean(values):{digits}} ± {statistics.stdev(values):{digits}}"


def spread_table(results: list[dict]) -> list[str]:
    """One row per (env, method, variant, encoder, steps), mean ± std over its seeds: best-probe R² per
    continuous confounder (held-out train / test settings), the per-head gap, test 5-step MSE at t ≥ H,
    and each head's I(c_i; T) in nats (Σ_i for runs that predate the per-head log)."""
    lines = []
    for env in dict.fromkeys(r["env"] for r in results):
        names = [n for n in env_info(env_id_of(env)).confounder_space.names if n not in CATEGORICAL]
        header = ["method", "steps", "seeds", *(f"{n} R² train / test" for n in names)]
        header += [f"{n} head gap" for n in names] + ["test 5-step (t≥H)", "I(c_i; T) per head (nats)"]
        lines += [f"\n### {env}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        groups: dict[tuple, list[dict]] = {}
        for r in (r for r in results if r["env"] == env and "probes" in r):
            key = (r["method"], variant_name(r.get("variant", {})), r["encoder"], r["steps"])
            groups.setdefault(key, []).append(r)
        for (method, variant, encoder, steps), runs in groups.items():
            label = f"{method} ({variant})" if variant else method
            cells = [f"{label}, {encoder}", str(steps), ",".join(str(r["seed"]) for r in runs)]
            for name in names:
                train = spread([best_r2(r, name, "held_out") for r in runs])
                cells.append(f"{train} / {spread([best_r2(r, name, 'test') for r in runs])}")
            for name in names:
                gaps = [r["probes"].get("disentanglement", {}).get(name) for r in runs]
                cells.append("—" if None in gaps else spread(gaps))
            multi = [r.get("prediction", {}).get("rest", {}).get("multi_step_mse") for r in runs]
            cells.append("—" if None in multi else spread(multi, ".4f"))
            cells.append(trajectory_terms(runs))
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def trajectory_terms(runs: list[dict]) -> str:
    """Each head's I(c_i; T) (mean ± std over the runs) from the last 10 % of training, or ``Σ`` of them
    for runs logged before the per-head entries existed; ``—`` without InfoNCE."""
    losses = [r.get("last_losses", {}) for r in runs]
    heads = sorted({k for last in losses for k in last if k.startswith("infonce_trajectory_head")})
    if heads and all(all(h in last for h in heads) for last in losses):
        return ", ".join(spread([last[h] for last in losses]) for h in heads)
    if all("infonce_trajectory_sum" in last for last in losses):
        return "Σ " + spread([last["infonce_trajectory_sum"] for last in losses])
    return "—"


def gradient_balance(runs: list[dict]) -> str:
    """The encoder's gradient norms from each loss over the last 10 % of training, ``"—"`` without both."""
    losses = [r.get("last_losses", {}) for r in runs]
    if not all("grad_norm_infonce" in last and "grad_norm_prediction" in last for last in losses):
        return "—"
    nce = sum(last["grad_norm_infonce"] for last in losses) / len(losses)
    prediction = sum(last["grad_norm_prediction"] for last in losses) / len(losses)
    return f"{nce:.3g} / {prediction:.3g}"


def default_runs(rows: list[dict], method: str) -> list[dict]:
    """``method``'s runs at its longest training, with the recipes' default encoder when it was run."""
    runs = [r for r in rows if r["method"] == method]
    if not runs:
        return []
    encoders = [r["encoder"] for r in runs]
    encoder = DEFAULT_ENCODER if DEFAULT_ENCODER in encoders else encoders[0]
    runs = [r for r in runs if r["encoder"] == encoder]
    longest = max(r["steps"] for r in runs)
    return [r for r in runs if r["steps"] == longest]


def mean_gaps(runs: list[dict], names: list[str]) -> list[float]:
    """Per confounder of ``names``, the runs' mean disentanglement gap (runs without one left out)."""
    gaps = []
    for name in names:
        values = [r["probes"]["disentanglement"][name] for r in runs if "disentanglement" in r["probes"]]
        if values:
            gaps.append(mean(values))
    return gaps


def summary_lines(results: list[dict]) -> list[str]:
    """``min_r2_train=``, ``min_gap_closed=`` and ``min_disentanglement=`` for the default domino (its
    longest training, with the recipes' default encoder ``set`` when it was run), over every env of
    the results; then ``min_disentanglement_factored=``, the same gap for ``domino_factored``."""
    min_r2, min_gap, min_disentanglement = math.inf, math.inf, math.inf
    min_factored = math.inf
    for env in dict.fromkeys(r["env"] for r in results):
        rows = [r for r in results if r["env"] == env and not r.get("variant")]  # the presets' defaults
        names = [n for n in env_info(env_id_of(env)).confounder_space.names if n not in CATEGORICAL]
        min_factored = min([min_factored, *mean_gaps(default_runs(rows, "domino_factored"), names)])
        domino = default_runs(rows, "domino")
        if not domino:
            continue
        longest = domino[0]["steps"]
        for name in names:
            min_r2 = min(min_r2, mean(best_r2(r, name, "held_out") for r in domino))
        min_disentanglement = min([min_disentanglement, *mean_gaps(domino, names)])

        def multi(method: str, rows=rows, steps=longest) -> float | None:
            chosen = [
                r["prediction"]["rest"]["multi_step_mse"]
                for r in rows
                if r["method"] == method and r["steps"] == steps
            ]
            return mean(chosen) if chosen else None

        none, oracle = multi("none"), multi("oracle")
        mine = mean(r["prediction"]["rest"]["multi_step_mse"] for r in domino)
        if none is not None and oracle is not None and none > oracle:
            min_gap = min(min_gap, (none - mine) / (none - oracle))

    def shown(value: float) -> str:  # inf: nothing to summarise (no domino, or no none/oracle pair)
        return "n/a" if math.isinf(value) else f"{value:.3f}"

    return [
        f"\nmin_r2_train={shown(min_r2)}",
        f"min_gap_closed={shown(min_gap)}",
        f"min_disentanglement={shown(min_disentanglement)}",
        f"min_disentanglement_factored={shown(min_factored)}",
    ]
