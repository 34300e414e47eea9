"""The paper's method and its baselines as configurations of the same classes (Sec. 5).

=========  ==============  ===========  =====  ===============  ========
preset     contexts N      context at   heads  multiple choice  InfoNCE
=========  ==============  ===========  =====  ===============  ========
domino     # confounders   input        3      yes              decomposed (Eq. 6)
domino_f.  # confounders   input        3      yes              decomposed, factor-sharing positives
mino       1 (entangled)   input        3      yes              I(c; T) only
tmcl       1 (entangled)   heads        3      yes              no
cadm       1 (entangled)   input        1      no               no
none       0 (no context)  —            1      no               no  (PETS-like)
oracle     1 (true u)      input        3      yes              no  (the ceiling)
ria        1 (entangled)   input        1      no               no  (RIA's relation loss instead)
=========  ==============  ===========  =====  ===============  ========

``domino_factored`` is ``domino`` with ``positives="shared_factor"``: head i's InfoNCE positive shares
only confounder i's value with the anchor (:mod:`~torchrl_domino.data.shared_factors`). It reads which
settings share a value, not the values: more than ``domino`` (setting identity), less than ``oracle``.

``ria`` (Guo et al., ICLR 2022) adds :class:`~torchrl_domino.objectives.RelationalInterventionLoss`
with its :class:`~torchrl_domino.modules.RelationalHead`: it needs no environment labels.

``oracle`` takes its encoder from ``encoder_factory`` (an
:class:`~torchrl_domino.modules.OracleContextEncoder`, which reads the true confounders).

DOMINO's context enters the prediction network's input, as Appendix D.1 says ("the input is given as a
concatenation of state, action, and context vector"), on top of T-MCL's three multiple-choice heads
and adaptive planning. CaDM's backward model and T-MCL's/PETS's ensembles are not part of the presets;
``ensemble_size`` adds an ensemble to any of them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

from torchrl_domino.data.shared_factors import check_positives
from torchrl_domino.modules import (
    ContextEncoder,
    ContextualDynamics,
    RelationalHead,
    TrajectoryEncoder,
    context_shape,
    transition_dim,
)
from torchrl_domino.objectives.cross_estimators import CrossEstimator
from torchrl_domino.objectives.domino import DominoLoss
from torchrl_domino.objectives.infonce import DecomposedInfoNCELoss
from torchrl_domino.objectives.prediction import PredictionLoss
from torchrl_domino.objectives.relational import RelationalInterventionLoss
from torchrl_domino.utils.checks import check_non_negative, check_positive_floats

NUM_CONFOUNDERS = -1  # sentinel: one context vector per confounder


@dataclass(frozen=True)
class ContextPreset:
    """How a method configures the shared parts (see the module docstring's table)."""

    name: str
    num_contexts: int  # NUM_CONFOUNDERS, 1, or 0 for no context
    context_mode: str
    num_heads: int
    multiple_choice: bool
    use_infonce: bool
    use_relation: bool = False  # RIA's relational intervention loss
    positives: str = "setting"  # InfoNCE's τ⁺: the anchor's setting, or factor-sharing ("shared_factor")
    cross_estimator: str = "floor"  # the cross term's estimator where the caller names none

    def resolve_num_contexts(self, num_confounders: int) -> int:
        return num_confounders if self.num_contexts == NUM_CONFOUNDERS else self.num_contexts


PRESETS: dict[str, ContextPreset] = {
    p.name: p
    for p in (
        ContextPreset("domino", NUM_CONFOUNDERS, "input", 3, True, True),
        # the positives pick which head holds which confounder; a binding cross term (cca) removes the
        # rest: with floor both heads read both factors (benchmarks/two_gains.py, docs/components.md)
        ContextPreset(
            "domino_factored",
            NUM_CONFOUNDERS,
            "input",
            3,
            True,
            True,
            positives="shared_factor",
            cross_estimator="cca",
        ),
        ContextPreset("mino", 1, "input", 3, True, True),
        ContextPreset("tmcl", 1, "heads", 3, True, False),
        ContextPreset("cadm", 1, "input", 1, False, False),
        ContextPreset("none", 0, "none", 1, False, False),
        ContextPreset("oracle", 1, "input", 3, True, False),
        ContextPreset("ria", 1, "input", 1, False, False, use_relation=True),
    )
}


def get_preset(name: str | ContextPreset) -> ContextPreset:
    """The preset called ``name``; raises ``ValueError`` listing the valid names."""
    if isinstance(name, ContextPreset):
        return name
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[name]


@dataclass
class ContextModel:
    """The parts one preset builds: hand them to a planner, a policy or your own loop."""

    preset: ContextPreset
    context_encoder: ContextEncoder | None
    trajectory_encoder: TrajectoryEncoder | None
    dynamics: ContextualDynamics
    loss: DominoLoss


def build_context_model(
    preset: str | ContextPreset,
    obs_dim: int,
    act_dim: int,
    num_confounders: int,
    history_len: int = 10,
    context_dim: int = 10,
    hidden_size: int = 200,
    depth: int = 4,
    ensemble_size: int = 1,
    trajectory_temperature: float = 0.004,
    context_temperature: float = 0.1,
    cross_estimator: str | CrossEstimator | None = None,
    negatives: str = "sampled",
    cross_weight: float = 1.0,
    positives: str | None = None,
    infonce_weight: float = 1.0,
    prediction_weight: float = 1.0,
    encoder_factory: Callable[..., ContextEncoder] | None = None,
    dynamics_factory: Callable[..., ContextualDynamics] | None = None,
    relation_temperature: float = 0.6,
    relation_weight: float = 1.0,
    intervention_samples: int | None = None,
) -> ContextModel:
    """Builds encoder, trajectory encoder, dynamics and loss for ``preset`` (paper defaults).

    ``encoder_factory(obs_dim, act_dim, num_contexts=N)`` and
    ``dynamics_factory(obs_dim, act_dim, context_size=, context_mode=, num_heads=)`` replace the
    default classes (the recipes pass Hydra partials here, so a user can point at their own class).
    With an ``encoder_factory``, ``history_len`` and ``context_dim`` are read from the encoder it
    builds (its attributes, or its output's shape: see :mod:`~torchrl_domino.modules.encoder_contract`);
    with a ``dynamics_factory``, ``hidden_size``, ``depth`` and ``ensemble_size`` are its own.
    ``relation_temperature``, ``relation_weight`` and ``intervention_samples`` configure the ``ria``
    preset's :class:`~torchrl_domino.objectives.RelationalInterventionLoss` (τ, its weight, M).
    ``negatives`` (``"sampled"``, the paper's, or ``"in_batch"``) is where InfoNCE's negatives come from
    (:class:`~torchrl_domino.objectives.DecomposedInfoNCELoss`); ``cross_weight`` multiplies its cross
    terms Σ_{i≠j} I(c_i; c_j) inside ``L_NCE`` (the paper's 1). ``positives`` (``None``: the preset's)
    picks InfoNCE's τ⁺: ``"setting"`` or ``"shared_factor"``, which needs one context per confounder.
    ``cross_estimator`` ``None`` is the preset's (``floor``; ``domino_factored``: ``cca``); a
    :class:`~torchrl_domino.objectives.cross_estimators.CrossEstimator` object is used as it is.
    """
    preset = get_preset(preset)
    check_positive_floats(
        trajectory_temperature=trajectory_temperature,
        context_temperature=context_temperature,
        relation_temperature=relation_temperature,
    )
    check_non_negative(
        infonce_weight=infonce_weight, prediction_weight=prediction_weight, relation_weight=relation_weight
    )
    num_contexts = preset.resolve_num_contexts(num_confounders)
    positives = check_positives(preset.positives if positives is None else positives)
    cross_estimator = preset.cross_estimator if cross_estimator is None else cross_estimator
    if positives == "shared_factor" and preset.use_infonce and num_contexts != num_confounders:
        raise ValueError(
            f"positives='shared_factor' gives each head one confounder: preset {preset.name!r} has "
            f"{num_contexts} context vector(s) for {num_confounders} confounders (use domino_factored)"
        )
    if encoder_factory is None and preset.name == "oracle":
        raise ValueError(
            "preset 'oracle' reads the true confounders: pass "
            "encoder_factory=partial(OracleContextEncoder, env_id=<the env id>)"
        )
    if encoder_factory is None:
        encoder_factory = partial(ContextEncoder, history_len=history_len, context_dim=context_dim)
    if dynamics_factory is None:
        dynamics_factory = partial(
            ContextualDynamics, hidden_size=hidden_size, depth=depth, ensemble_size=ensemble_size
        )
    encoder = encoder_factory(obs_dim, act_dim, num_contexts=num_contexts) if num_contexts > 0 else None
    if encoder is not None:
        history_len = getattr(encoder, "history_len", history_len)
        built_contexts, context_dim = context_shape(encoder, history_len, transition_dim(obs_dim, act_dim))
        if built_contexts != num_contexts:
            raise ValueError(
                f"the encoder writes {built_contexts} context vectors; preset {preset.name!r} needs "
                f"num_contexts={num_contexts}"
            )
    dynamics = dynamics_factory(
        obs_dim,
        act_dim,
        context_size=num_contexts * context_dim,
        context_mode=preset.context_mode,
        num_heads=preset.num_heads,
    )
    prediction = PredictionLoss(dynamics, encoder, multiple_choice=preset.multiple_choice)
    trajectory_encoder = None
    infonce = None
    if preset.use_infonce:
        # h_w reads segments as g_φ reads histories: the same architecture (the paper's MLP by default)
        trajectory_encoder = TrajectoryEncoder(
            obs_dim,
            act_dim,
            history_len,
            context_dim,
            architecture=getattr(encoder, "architecture", "mlp"),
            **getattr(encoder, "set_options", {}),
        )
        infonce = DecomposedInfoNCELoss(
            encoder,
            trajectory_encoder,
            trajectory_temperature,
            context_temperature,
            cross_estimator,
            negatives=negatives,
            cross_weight=cross_weight,
            positives=positives,
        )
    relation = None
    if preset.use_relation:
        head = RelationalHead(num_contexts * context_dim)
        relation = RelationalInterventionLoss(
            encoder, dynamics, head, relation_temperature, intervention_samples
        )
    loss = DominoLoss(
        prediction,
        infonce,
        prediction_weight=prediction_weight,
        infonce_weight=infonce_weight,
        relation_loss=relation,
        relation_weight=relation_weight,
    )
    return ContextModel(preset, encoder, trajectory_encoder, dynamics, loss)
