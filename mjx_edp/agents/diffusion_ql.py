"""Diffusion-QL (Wang, Hunt & Zhou, ICLR 2023), the baseline EDP accelerates (Table 4).

Diffusion-QL is the TD3-style diffusion policy without the action approximation: K = 5 steps of
the vp schedule, the policy-improvement action drawn through the full DDPM reverse chain with
back-propagation, a' for the TD target drawn with the same chain from the target policy. It is
therefore `edp.update` under `config.diffusion_ql_preset()`, which sets exactly those fields;
this module names it, gives it the common agent interface and registers it.

Differences from the original code that we keep on purpose (so the speed comparison is one
program against another with the same networks and optimiser): EDP's Table 3 learning rate and
gradient clip, EDP's time embedding, and |Q| normalisation by the chosen critic itself.
"""

from __future__ import annotations

import jax

from mjx_edp.agents import edp
from mjx_edp.agents.config import EDPConfig, diffusion_ql_preset
from mjx_edp.agents.spec import per_family, register
from mjx_edp.diffusion.samplers import SamplingConfig

DiffusionQLState = edp.EDPState


def default_config(family: str = "locomotion", **overrides) -> EDPConfig:
    return diffusion_ql_preset(family, **overrides)


def init(key: jax.Array, obs_dim: int, act_dim: int, config: EDPConfig | None = None):
    config = config or default_config()
    if config.use_action_approximation:
        raise ValueError(
            "Diffusion-QL back-propagates through the chain: approximation must be off"
        )
    return edp.init(key, obs_dim, act_dim, config)


update = edp.update


DDPM_SAMPLING = SamplingConfig(method="ddpm")


def act(state, obs, key, sampling_config: SamplingConfig = DDPM_SAMPLING):
    """Diffusion-QL samples with its own K-step DDPM chain (EAS optional, as for EDP)."""
    return edp.act(state, obs, key, sampling_config)


register(
    "diffusion_ql",
    init=init,
    update=update,
    act=act,
    config_class=EDPConfig,
    presets=per_family(diffusion_ql_preset),
    # its own K-step DDPM chain, with EAS over 50 candidates as EDP's (Alg. 2)
    eval_sampling=SamplingConfig(method="ddpm", num_candidates=50),
    traced_eta=True,  # EDP's update, eta traced the same way
    eta_metrics=edp.IMPROVEMENT_METRICS,
)
