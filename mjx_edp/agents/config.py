"""Typed, frozen hyper-parameters of every agent, and the per-task-family presets (Table 3).

Configs are hashable frozen dataclasses: they ride in the agent state as static pytree data, so
every field that changes shapes or control flow is a compile-time constant.

The extra factor alpha (authors' code). The paper (Alg. 1) writes the TD3 policy loss as
`L_diff + eta * L_pi` with eta = Table 3's "loss weight" (1.0). The authors' published code
additionally multiplies the normalised Q term by alpha = 2.0 (TD3+BC's lambda = alpha / mean|Q|
form). We expose both: `EDPConfig.eta` and `EDPConfig.alpha`, effective weight eta * alpha on the
TD3 term. Default: alpha = 2.0, because the paper's reported numbers were produced with the
authors' code, which is what we reproduce; set alpha = 1.0 for the loss as printed in the paper.
alpha applies only to the TD3 variant (CRR and IQL weight the log-likelihood by exp(A / beta)).

Reward normalization (authors' code). The paper is silent on it; the authors' EDP-IQL command
scales locomotion rewards by 1000 / (max - min episode return) (IQL's own recipe), so the IQL
preset does too on locomotion (`reward_normalization="return_range"`; "none" for raw rewards).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.envs.spec import FAMILIES  # the agent presets are per env family

# Table 3 (Adroit and Kitchen rows are out of scope).
TABLE3 = {
    "locomotion": dict(lr=3e-4, grad_clip=5.0, eta=1.0, epochs=2000, batch_size=256),
    "antmaze": dict(lr=3e-4, grad_clip=5.0, eta=1.0, epochs=1000, batch_size=256),
}
STEPS_PER_EPOCH = 1000

# What the authors evaluate with: DPM-Solver 15 NFE plus EAS over 50 candidates (Alg. 2).
EVAL_SAMPLING = SamplingConfig(num_candidates=50)


@dataclasses.dataclass(frozen=True)
class EDPConfig:
    """EDP (and, through presets, Diffusion-QL and diffusion BC)."""

    algo: str = "td3"  # policy improvement: "td3" | "crr" | "iql"
    # diffusion policy (K = 1000, the paper's long chain; 3 x 256 MLP, appendix C.5)
    num_diffusion_steps: int = 1000
    schedule: str = "linear"
    hidden: tuple[int, ...] = (256, 256, 256)
    layer_norm: bool = False
    critic_layer_norm: bool = False
    # optimisation (Table 3)
    lr: float = 3e-4
    grad_clip: float | None = 5.0
    batch_size: int = 256
    discount: float = 0.99
    eta: float = 1.0  # Table 3 "loss weight"; 0 gives diffusion BC
    alpha: float = 2.0  # authors' extra factor on the TD3 term (module docstring)
    # targets (Diffusion-QL's schedule, kept by the authors' code)
    critic_tau: float = 0.005
    policy_tau: float = 0.005
    policy_target_every: int = 5
    policy_target_start: int = 1000
    # Eqn 9 switch: False back-propagates through the full reverse chain (the Diffusion-QL way)
    use_action_approximation: bool = True
    # a' ~ target policy in TD targets (and the chain used when the approximation is off)
    sampling: SamplingConfig = SamplingConfig()
    # CRR (A.2)
    crr_beta: float = 1.0
    crr_num_samples: int = 10
    crr_sigma: float = 1.0
    crr_weight_max: float = 20.0
    # IQL (A.3)
    iql_expectile: float = 0.7
    iql_beta: float = 3.0
    iql_weight_max: float = 100.0
    # antmaze (the authors' code)
    reward_transform: str = "none"  # "none" | "minus_one" (IQL) | "shift_scale" ((r - 0.5) * 4)
    # Dataset rewards x 1000 / (max - min episode return) before training ("return_range"), as the
    # authors' EDP-IQL command (`--norm_reward=True`); applied once to the dataset at load time
    # (`data.dataset.reward_scale`), so runs on datasets of different scales stay one program.
    reward_normalization: str = "none"  # "none" | "return_range"
    max_q_backup: bool = False
    max_q_samples: int = 10

    def __post_init__(self):
        if self.algo not in ("td3", "crr", "iql"):
            raise ValueError(f"algo must be td3, crr or iql, got {self.algo!r}")
        if self.reward_transform not in ("none", "minus_one", "shift_scale"):
            raise ValueError(f"unknown reward_transform {self.reward_transform!r}")
        if self.reward_normalization not in ("none", "return_range"):
            raise ValueError(
                f"reward_normalization must be none or return_range, got {self.reward_normalization!r}"
            )

    def replace(self, **kw) -> EDPConfig:
        return dataclasses.replace(self, **kw)


@dataclasses.dataclass(frozen=True)
class TD3BCConfig:
    """TD3+BC (Fujimoto & Gu 2021; appendix A.1); its own defaults, not Table 3's."""

    hidden: tuple[int, ...] = (256, 256, 256)
    lr: float = 3e-4
    grad_clip: float | None = None
    batch_size: int = 256
    discount: float = 0.99
    tau: float = 0.005
    alpha: float = 2.5  # lambda = alpha / mean |Q1|
    policy_delay: int = 2
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    normalize_obs: bool = True
    reward_transform: str = "none"
    # Raw dataset rewards, always: a constant, not a field (`EDPConfig.reward_normalization`).
    reward_normalization: ClassVar[str] = "none"

    def replace(self, **kw) -> TD3BCConfig:
        return dataclasses.replace(self, **kw)


def _family(family: str) -> dict:
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    return TABLE3[family]


def edp_preset(algo: str = "td3", family: str = "locomotion", **overrides) -> EDPConfig:
    """EDP with Table 3's numbers for the family and the authors' antmaze changes."""
    t = _family(family)
    kw: dict = dict(algo=algo, lr=t["lr"], grad_clip=t["grad_clip"], eta=t["eta"])
    kw["batch_size"] = t["batch_size"]
    if family == "antmaze":
        kw["reward_transform"] = "minus_one" if algo == "iql" else "shift_scale"
        if algo == "iql":
            kw.update(iql_expectile=0.9, iql_beta=10.0)
    elif algo == "iql":
        # The authors' EDP-IQL command normalizes locomotion rewards (`--norm_reward=True`; their
        # ant-maze runs do not); without it hopper-medium's weights saturate and the policy
        # collapses early (docs/findings.md).
        kw["reward_normalization"] = "return_range"
    kw.update(overrides)
    return EDPConfig(**kw)


def diffusion_bc_preset(family: str = "locomotion", **overrides) -> EDPConfig:
    """The EDP policy without Q guidance (eta = 0). Critics still train: EAS can use them."""
    return edp_preset("td3", family, **{"eta": 0.0, **overrides})


def diffusion_ql_preset(family: str = "locomotion", **overrides) -> EDPConfig:
    """Diffusion-QL (Wang et al. 2023): K = 5 vp, DDPM chain with back-propagation, alpha = 1."""
    kw = dict(
        num_diffusion_steps=5,
        schedule="vp",
        use_action_approximation=False,
        sampling=SamplingConfig(method="ddpm"),
        alpha=1.0,
        max_q_backup=family == "antmaze",
    )
    kw.update(overrides)
    return edp_preset("td3", family, **kw)


def td3bc_preset(family: str = "locomotion", **overrides) -> TD3BCConfig:
    kw: dict = {}
    if family == "antmaze":
        kw["reward_transform"] = "shift_scale"
    _family(family)
    kw.update(overrides)
    return TD3BCConfig(**kw)


def train_steps(family: str) -> int:
    """Table 3 training length in gradient steps (epochs x 1000)."""
    return _family(family)["epochs"] * STEPS_PER_EPOCH
