"""The paper's tables as plans: which cells (dataset x algorithm, or an evaluation variant of a
trained cell) each table holds, in the order they are run.

Two kinds of cell:
- a *training* cell is one training run (`mjx_edp.train.loop.train`, every seed under `vmap`) of
  a registered algorithm (`mjx_edp.agents`) on a dataset; its summary goes to the table it belongs to;
- an *evaluation* cell re-evaluates the saved checkpoints of a training cell (its `source`) with
  other sampler settings, without retraining: Table 6's TD3+BC with EAS, and the C.4 ablations.

Tables (`TABLES`):
- `locomotion`: Table 5's gym rows, 9 datasets x {EDP-TD3, EDP-CRR, EDP-IQL, TD3+BC, diffusion BC};
- `antmaze`: Table 5's ant-maze rows, 6 datasets x {EDP-IQL, EDP-TD3, EDP-CRR, diffusion BC};
- `table6`: TD3+BC, TD3+BC with EAS at evaluation, EDP-TD3 on the 9 gym datasets; its TD3+BC and
  EDP-TD3 cells are the `locomotion` ones (one run each, shared), only `td3bc_eas` is its own;
- `ablations`: C.4 on the gym datasets, EDP-TD3's checkpoints evaluated with policy scaling
  tau in {0.5, 1, 1.5, 2} and initial-noise scale in {0, 0.25, 0.5, 1}. C.4 presents both as
  alternatives to EAS ("still falls behind EAS"), so they are evaluated without EAS
  (`num_candidates` = 1); the other sampler settings stay the run's (DPM-Solver, 15 NFE).
- `samplers`: EDP-TD3's checkpoints on five gym datasets (the three medium-expert mixtures, one
  medium, one medium-replay) evaluated with each of `POLICY_SAMPLERS` at the paper's cost of 15
  network evaluations, with EAS over 50 candidates and with one sample.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any

from mjx_edp.data import catalog
from mjx_edp.envs.spec import env_names, env_spec

LOCOMOTION_ENVS = env_names("locomotion")
LOCOMOTION_QUALITIES = ("medium", "medium-replay", "medium-expert")  # the paper's gym rows
LOCOMOTION_DATASETS = tuple(f"{e}-{q}" for e in LOCOMOTION_ENVS for q in LOCOMOTION_QUALITIES)
ANTMAZE_DATASETS = tuple(d for e in env_names("antmaze") for d in env_spec(e).datasets)

LOCOMOTION_ALGOS = ("edp_td3", "edp_crr", "edp_iql", "td3bc", "diffusion_bc")
ANTMAZE_ALGOS = ("edp_iql", "edp_td3", "edp_crr", "diffusion_bc")

POLICY_SCALES = (0.5, 1.0, 1.5, 2.0)  # C.4 policy scaling tau
INIT_NOISE_SCALES = (0.0, 0.25, 0.5, 1.0)  # C.4 initial-noise scale
ABLATION_CANDIDATES = 1  # no EAS: the C.4 methods are alternatives to it
EAS_ALGO = "td3bc_eas"

# Samplers compared on the policies, all at the paper's 15 network evaluations: its DPM-Solver-3
# over time-uniform steps (the runs' own), the same solver over time-quadratic steps, and
# DPM-Solver++ (Lu et al., 2022) 2M over logSNR-uniform and 3S over time-quadratic steps, the two
# closest to exact samples on `benchmarks/sampler_fidelity.py`'s Gaussian mixtures at 15 NFE.
POLICY_SAMPLERS = {
    "dpm3_time_uniform": (("method", "dpm_solver"), ("order", 3), ("spacing", "time_uniform")),
    "dpm3_time_quadratic": (("method", "dpm_solver"), ("order", 3), ("spacing", "time_quadratic")),
    "pp2m_logsnr": (("method", "dpm_solver_pp_2m"), ("spacing", "logsnr")),
    "pp3s_time_quadratic": (("method", "dpm_solver_pp_3s"), ("spacing", "time_quadratic")),
}
SAMPLER_LABELS = {
    "dpm3_time_uniform": "DPM-Solver-3, time-uniform (the paper's)",
    "dpm3_time_quadratic": "DPM-Solver-3, time-quadratic",
    "pp2m_logsnr": "DPM-Solver++ 2M, logSNR",
    "pp3s_time_quadratic": "DPM-Solver++ 3S, time-quadratic",
}
SAMPLER_NFE = 15
SAMPLER_CANDIDATES = (50, 1)  # EAS over 50 candidates; one sample
SAMPLER_DATASETS = (
    "hopper-medium-expert",
    "walker2d-medium-expert",
    "halfcheetah-medium-expert",
    "hopper-medium",
    "walker2d-medium-replay",
)

# Readable names, for the report.
ALGO_LABELS = {
    "edp_td3": "EDP-TD3",
    "edp_crr": "EDP-CRR",
    "edp_iql": "EDP-IQL",
    "td3bc": "TD3+BC",
    "diffusion_bc": "diffusion BC",
    EAS_ALGO: "TD3+BC + EAS",
}


@dataclasses.dataclass(frozen=True)
class Cell:
    table: str  # whose summary directory it writes to: results/metrics/<table>/<key>.json
    dataset: str
    algo: str  # a training algorithm, or an evaluation variant's name
    source_algo: str | None = None  # evaluation cells: the training algorithm evaluated
    sampling: tuple[tuple[str, Any], ...] = ()  # evaluation cells: `sampling.*` overrides

    @property
    def key(self) -> str:
        return f"{self.dataset}__{self.algo}"

    @property
    def kind(self) -> str:
        return "train" if self.source_algo is None else "evaluate"

    @property
    def family(self) -> str:
        return env_spec(self.env).family

    @property
    def env(self) -> str:
        return catalog.dataset_spec(self.dataset).env

    @property
    def source(self) -> Cell | None:
        """The training cell an evaluation cell reads its checkpoints from."""
        if self.source_algo is None:
            return None
        return Cell(self.family, self.dataset, self.source_algo)


def _train(table: str, datasets, algos) -> tuple[Cell, ...]:
    return tuple(Cell(table, d, a) for d in datasets for a in algos)


def tau_name(tau: float) -> str:
    return f"edp_td3_tau{tau:g}"


def noise_name(scale: float) -> str:
    return f"edp_td3_noise{scale:g}"


def _table6() -> tuple[Cell, ...]:
    cells = []
    for d in LOCOMOTION_DATASETS:
        cells += [
            Cell("locomotion", d, "td3bc"),
            Cell("table6", d, EAS_ALGO, "td3bc"),  # N and T: the run's sampling section (50, 1)
            Cell("locomotion", d, "edp_td3"),
        ]
    return tuple(cells)


def sampler_name(sampler: str, candidates: int) -> str:
    return f"edp_td3_{sampler}_" + (f"eas{candidates}" if candidates > 1 else "one")


def _samplers() -> tuple[Cell, ...]:
    return tuple(
        Cell(
            "samplers",
            d,
            sampler_name(name, n),
            "edp_td3",
            (*settings, ("nfe", SAMPLER_NFE), ("num_candidates", n)),
        )
        for d in SAMPLER_DATASETS
        for name, settings in POLICY_SAMPLERS.items()
        for n in SAMPLER_CANDIDATES
    )


def _ablations() -> tuple[Cell, ...]:
    cells = []
    off = ("num_candidates", ABLATION_CANDIDATES)
    for d in LOCOMOTION_DATASETS:
        cells += [
            Cell("ablations", d, tau_name(t), "edp_td3", (("policy_scale", t), off))
            for t in POLICY_SCALES
        ]
        cells += [
            Cell("ablations", d, noise_name(s), "edp_td3", (("init_noise_scale", s), off))
            for s in INIT_NOISE_SCALES
        ]
    return tuple(cells)


TABLES: dict[str, tuple[Cell, ...]] = {
    "locomotion": _train("locomotion", LOCOMOTION_DATASETS, LOCOMOTION_ALGOS),
    "antmaze": _train("antmaze", ANTMAZE_DATASETS, ANTMAZE_ALGOS),
    "table6": _table6(),
    "ablations": _ablations(),
    "samplers": _samplers(),
}
ALL = "all"  # every table (`_everything`)


class PlanError(ValueError):
    """A bad table or --only name; the message lists the valid choices."""


def _everything() -> tuple[Cell, ...]:
    """Every cell once: the training cells in table order, each followed by the evaluation
    cells of its checkpoints (so those run while the checkpoints are fresh on the machine)."""
    cells = [c for t in TABLES.values() for c in t]
    evals: dict[Cell, list[Cell]] = {}
    for c in cells:
        if c.source is not None:
            evals.setdefault(c.source, []).append(c)
    out: dict[Cell, None] = {}
    for c in cells:
        if c.kind == "train" and c not in out:
            out[c] = None
            out.update(dict.fromkeys(evals.get(c, [])))
    return tuple(out)


def cells_of(table: str) -> tuple[Cell, ...]:
    if table == ALL:
        return _everything()
    if table not in TABLES:
        raise PlanError(f"unknown table {table!r}; choose from {[*TABLES, ALL]}")
    return TABLES[table]


def select(table: str, only: list[str] | tuple[str, ...] = ()) -> tuple[Cell, ...]:
    """The table's cells, narrowed by `only` (dataset and/or algorithm names: a cell is kept when
    its dataset is among the named datasets, if any, and its algorithm among the named ones; an
    algorithm also keeps the evaluation cells made from its checkpoints, so `--only edp_td3` in
    table `all` brings its C.4 ablations, and `--only td3bc` in table6 TD3+BC + EAS). A cell's
    key, DATASET__ALGO, names that cell besides: `halfcheetah-medium__edp_td3 halfcheetah-medium
    halfcheetah-medium-replay td3bc` is that cell and TD3+BC on both datasets."""
    cells = cells_of(table)
    datasets = {c.dataset for c in cells}
    algos = {c.algo for c in cells}
    keys = {c.key for c in cells}
    bad = [o for o in only if o not in datasets and o not in algos and o not in keys]
    if bad:
        names = sorted(datasets | algos | keys)
        close = [m[0] for o in bad if (m := difflib.get_close_matches(o, names, n=1))]
        raise PlanError(
            f"--only {bad}: not in table {table!r}"
            + (f" (did you mean {', '.join(map(repr, close))}?)" if close else "")
            + f"; datasets: {sorted(datasets, key=_order)}; "
            f"algorithms: {sorted(algos, key=_order)}; or a cell as DATASET__ALGO"
        )
    named = {o for o in only if o in keys}
    want_d = {o for o in only if o in datasets}
    want_a = {o for o in only if o in algos}
    crossed = bool(want_d or want_a) or not named  # keys alone: just those cells
    return tuple(
        c
        for c in cells
        if c.key in named
        or (
            crossed
            and (not want_d or c.dataset in want_d)
            and (not want_a or c.algo in want_a or c.source_algo in want_a)
        )
    )


def with_sources(cells: tuple[Cell, ...]) -> tuple[Cell, ...]:
    """The cells in run order, each evaluation cell's training cell placed before it (once)."""
    out: dict[Cell, None] = {}
    for c in cells:
        if c.source is not None:
            out.setdefault(c.source, None)
        out.setdefault(c, None)
    return tuple(out)


def _order(name: str) -> tuple[int, str]:
    """Plan order for error messages (the order of the tables, not alphabetical)."""
    names = [c.dataset for t in TABLES.values() for c in t] + [
        c.algo for t in TABLES.values() for c in t
    ]
    return (names.index(name) if name in names else len(names), name)
