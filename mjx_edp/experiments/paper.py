"""The paper's reference numbers (EDP appendix, Tables 4, 5 and 6), transcribed as printed.

These are **D4RL numbers** (gym-locomotion `-v2`, ant-maze `-v0` datasets, 10 evaluation
episodes), not results on our regenerated datasets: the report shows them beside ours, labelled
so. Keys are our dataset names (D4RL's without the version suffix). Kitchen and Adroit rows are
out of this project's scope and not transcribed.

`PRINTED_AVERAGES` holds the "average" rows as printed; two of them do not equal the mean of
their own rows (Table 5 ant-maze "Best": EDP-TD3 80.5 vs 84.8 from the rows, EDP-IQL 89.2 vs
80.8), and Table 5's halfcheetah-medium-expert EDP-IQL has Best (80.9) below Average (86.7).
We keep them as printed; the report computes its averages from the rows.
"""

from __future__ import annotations

D4RL_LABEL = "paper, D4RL datasets"

# Table 5: (Average = RAT, Best = OMS) per dataset for EDP trained with TD3, CRR and IQL.
TABLE5: dict[str, dict[str, tuple[float, float]]] = {
    "halfcheetah-medium": {
        "edp_td3": (52.1, 52.8),
        "edp_crr": (49.2, 50.2),
        "edp_iql": (48.1, 48.7),
    },
    "hopper-medium": {"edp_td3": (81.9, 98.6), "edp_crr": (78.7, 95.0), "edp_iql": (63.1, 97.3)},
    "walker2d-medium": {"edp_td3": (86.9, 89.6), "edp_crr": (82.5, 85.8), "edp_iql": (85.4, 88.7)},
    "halfcheetah-medium-replay": {
        "edp_td3": (49.4, 50.4),
        "edp_crr": (43.5, 47.8),
        "edp_iql": (43.8, 45.5),
    },
    "hopper-medium-replay": {
        "edp_td3": (101.0, 102.7),
        "edp_crr": (99.0, 101.7),
        "edp_iql": (99.1, 100.9),
    },
    "walker2d-medium-replay": {
        "edp_td3": (94.9, 97.7),
        "edp_crr": (63.3, 89.8),
        "edp_iql": (84.0, 93.4),
    },
    "halfcheetah-medium-expert": {
        "edp_td3": (95.5, 97.1),
        "edp_crr": (85.6, 93.5),
        "edp_iql": (86.7, 80.9),
    },
    "hopper-medium-expert": {
        "edp_td3": (97.4, 112.0),
        "edp_crr": (92.9, 109.4),
        "edp_iql": (99.6, 95.7),
    },
    "walker2d-medium-expert": {
        "edp_td3": (110.2, 112.0),
        "edp_crr": (110.1, 112.3),
        "edp_iql": (109.0, 111.5),
    },
    "antmaze-umaze": {"edp_td3": (96.6, 98.3), "edp_crr": (95.9, 98.0), "edp_iql": (94.2, 98.0)},
    "antmaze-umaze-diverse": {
        "edp_td3": (69.5, 79.9),
        "edp_crr": (15.9, 80.0),
        "edp_iql": (79.0, 90.0),
    },
    "antmaze-medium-play": {
        "edp_td3": (0.0, 89.1),
        "edp_crr": (33.5, 82.0),
        "edp_iql": (81.8, 89.0),
    },
    "antmaze-medium-diverse": {
        "edp_td3": (6.4, 97.0),
        "edp_crr": (32.7, 72.0),
        "edp_iql": (82.3, 88.0),
    },
    "antmaze-large-play": {
        "edp_td3": (1.6, 71.5),
        "edp_crr": (26.0, 57.0),
        "edp_iql": (42.3, 52.0),
    },
    "antmaze-large-diverse": {
        "edp_td3": (4.4, 73.0),
        "edp_crr": (58.5, 71.0),
        "edp_iql": (60.6, 68.0),
    },
}

# Table 6 (RAT): "TD3+Diff" = EDP-TD3, "TD3+EAS" = TD3+BC evaluated with EAS, "TD3" = TD3+BC.
TABLE6: dict[str, dict[str, float]] = {
    "halfcheetah-medium": {"edp_td3": 52.1, "td3bc_eas": 48.7, "td3bc": 47.8},
    "hopper-medium": {"edp_td3": 81.9, "td3bc_eas": 50.8, "td3bc": 54.0},
    "walker2d-medium": {"edp_td3": 86.9, "td3bc_eas": 77.7, "td3bc": 53.4},
    "halfcheetah-medium-replay": {"edp_td3": 49.4, "td3bc_eas": 44.4, "td3bc": 44.1},
    "hopper-medium-replay": {"edp_td3": 101.0, "td3bc_eas": 59.8, "td3bc": 59.1},
    "walker2d-medium-replay": {"edp_td3": 94.9, "td3bc_eas": 74.8, "td3bc": 71.6},
    "halfcheetah-medium-expert": {"edp_td3": 95.5, "td3bc_eas": 85.9, "td3bc": 92.3},
    "hopper-medium-expert": {"edp_td3": 97.4, "td3bc_eas": 71.9, "td3bc": 95.1},
    "walker2d-medium-expert": {"edp_td3": 110.2, "td3bc_eas": 108.4, "td3bc": 110.0},
}

# Table 4 (OMS): Diffusion-QL as quoted from its paper, the authors' JAX re-implementation with
# Diffusion-QL's settings, and EDP.
TABLE4: dict[str, dict[str, float]] = {
    "halfcheetah-medium": {"diffusion_ql": 51.5, "dql_jax": 52.3, "edp": 52.8},
    "hopper-medium": {"diffusion_ql": 96.6, "dql_jax": 95.3, "edp": 98.6},
    "walker2d-medium": {"diffusion_ql": 87.3, "dql_jax": 86.9, "edp": 89.6},
    "halfcheetah-medium-replay": {"diffusion_ql": 48.3, "dql_jax": 50.3, "edp": 50.4},
    "hopper-medium-replay": {"diffusion_ql": 102.0, "dql_jax": 101.8, "edp": 102.7},
    "walker2d-medium-replay": {"diffusion_ql": 98.0, "dql_jax": 96.3, "edp": 97.7},
    "halfcheetah-medium-expert": {"diffusion_ql": 97.2, "dql_jax": 97.3, "edp": 97.1},
    "hopper-medium-expert": {"diffusion_ql": 112.3, "dql_jax": 113.1, "edp": 112.0},
    "walker2d-medium-expert": {"diffusion_ql": 111.2, "dql_jax": 111.5, "edp": 112.0},
    "antmaze-umaze": {"diffusion_ql": 96.0, "dql_jax": 93.4, "edp": 93.4},
    "antmaze-umaze-diverse": {"diffusion_ql": 84.0, "dql_jax": 74.0, "edp": 66.0},
    "antmaze-medium-play": {"diffusion_ql": 79.8, "dql_jax": 96.0, "edp": 88.0},
    "antmaze-medium-diverse": {"diffusion_ql": 82.0, "dql_jax": 82.0, "edp": 96.0},
    "antmaze-large-play": {"diffusion_ql": 49.0, "dql_jax": 66.0, "edp": 60.0},
    "antmaze-large-diverse": {"diffusion_ql": 61.7, "dql_jax": 60.0, "edp": 64.0},
}
TABLE4_LABELS = {"diffusion_ql": "Diffusion-QL", "dql_jax": "DQL (JAX)", "edp": "EDP"}

# The "average" rows as printed: (table, family, column) -> value.
PRINTED_AVERAGES: dict[tuple[str, str, str], float] = {
    ("table5", "locomotion", "edp_td3 rat"): 85.5,
    ("table5", "locomotion", "edp_td3 oms"): 90.3,
    ("table5", "locomotion", "edp_crr rat"): 78.3,
    ("table5", "locomotion", "edp_crr oms"): 87.3,
    ("table5", "locomotion", "edp_iql rat"): 79.9,
    ("table5", "locomotion", "edp_iql oms"): 84.7,
    ("table5", "antmaze", "edp_td3 rat"): 29.8,
    ("table5", "antmaze", "edp_td3 oms"): 80.5,
    ("table5", "antmaze", "edp_crr rat"): 43.8,
    ("table5", "antmaze", "edp_crr oms"): 76.7,
    ("table5", "antmaze", "edp_iql rat"): 73.4,
    ("table5", "antmaze", "edp_iql oms"): 89.2,
    ("table6", "locomotion", "edp_td3"): 85.5,
    ("table6", "locomotion", "td3bc_eas"): 69.2,
    ("table6", "locomotion", "td3bc"): 69.7,
    ("table4", "locomotion", "diffusion_ql"): 89.4,
    ("table4", "locomotion", "dql_jax"): 89.4,
    ("table4", "locomotion", "edp"): 90.3,
    ("table4", "antmaze", "diffusion_ql"): 75.4,
    ("table4", "antmaze", "dql_jax"): 78.6,
    ("table4", "antmaze", "edp"): 77.9,
}


def table5(dataset: str, algo: str) -> tuple[float, float | None] | None:
    """(RAT, OMS) the paper reports for a Table 5 cell; TD3+BC's RAT comes from Table 6 (the
    paper gives no OMS for it), diffusion BC has no number in these tables."""
    if algo in TABLE5.get(dataset, {}):
        return TABLE5[dataset][algo]
    if algo == "td3bc" and dataset in TABLE6:
        return (TABLE6[dataset]["td3bc"], None)
    return None
