"""The run configuration: typed, frozen dataclasses are the source of truth.

Hydra's YAML files (`mjx_edp/conf/`) only select a config group (`env=`, `algo=`) and override
fields; `RunConfig.from_dict` turns the composed tree into these dataclasses and `validate`
rejects bad values with one `ConfigError` naming the key, the value and the valid choices.

Defaults that depend on other keys are resolved here, once (`resolve`):
- `dataset`: `antmaze-umaze` for ant_maze, `<env>-medium` for the runners; with `dataset_path`
  and no `dataset`, the label comes from the file (its metadata's name, else its file name);
- `algo.name: auto`: `edp_iql` for ant_maze, `edp_td3` for locomotion (the paper's choices,
  `agents.registry.DEFAULT_AGENT`);
- `sampling.method: auto`: the agent's own evaluation sampler (DPM-Solver for EDP, DDPM for
  Diffusion-QL), with EAS over `sampling.num_candidates` (50, Alg. 2);
- `eval.backend: auto`: MuJoCo C physics (`c`) on CPU, MJX on accelerators;
- `train.chunk`: evaluations, checkpoints and the last step fall between compiled chunks, so the
  chunk is the largest divisor of `eval.every`, `train.checkpoint_every` and `train.steps` that
  is at most the value given (`eval.every=200` trains in chunks of 200, not the default 1000);
  a chunk that already divides them is kept, so such configs give the same results as ever.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Mapping
from typing import Any

import jax

from mjx_edp.agents.registry import DEFAULT_AGENT, agent_spec
from mjx_edp.agents.spec import agent_names
from mjx_edp.data import catalog
from mjx_edp.diffusion.samplers import METHODS as SAMPLING_METHODS
from mjx_edp.diffusion.samplers import SPACINGS as SAMPLING_SPACINGS
from mjx_edp.diffusion.samplers import SamplingConfig
from mjx_edp.envs.spec import EnvSpec, env_names, env_spec

log = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A bad configuration value; the CLI prints it as one line and exits non-zero."""


@dataclasses.dataclass(frozen=True)
class EnvSection:
    name: str = "hopper"
    episode_length: int | None = None  # None -> the task's (1000; ant-maze umaze 700)


@dataclasses.dataclass(frozen=True)
class AlgoSection:
    """The agent, and the fields of its config class that the run sets: `algo.eta=0.5`,
    `algo.hidden=[64,64]`, `algo.batch_size=128` (any field of `agent_spec(name).config_class`,
    type-checked against it). A field not set is the preset's (Table 3, per task family:
    `agents.config`). In a config tree the section is flat: `{"name": ..., field: value, ...}`."""

    name: str = "auto"
    params: Mapping[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class TrainSection:
    steps: int = 10_000
    chunk: int = 1000  # updates fused in one compiled `lax.scan` between host visits; at most
    # this many: `resolve` lowers it to divide eval.every, checkpoint_every and steps
    checkpoint_every: int | None = None  # None -> eval.every
    keep_checkpoints: int | None = None  # None keeps all (the eval CLI evaluates them)


@dataclasses.dataclass(frozen=True)
class EvalSection:
    every: int = 5000  # in updates; evaluations also at the last step
    episodes: int = 100
    backend: str = "auto"  # "auto" | "mjx" | "c"
    at_start: bool = False  # also evaluate the untrained policy at step 0
    policy_block: int | None = None  # episodes per policy call; None -> 25 on CPU, all elsewhere
    # With policy blocks: roll out in stages of shrinking batches that set ended episodes aside
    # (`evaluator.make_evaluator`; the same episodes, 2-3x faster on CPU for a half-trained hopper)
    compact: bool = True
    # Skip the loop's evaluations and only keep their checkpoints, to evaluate them all at once
    # afterwards in one batched program (`eval.batch`; the experiments runner does this, with
    # the same keys, so the same scores): fewer, larger programs for a GPU, where the loop's
    # evaluations of a few hundred episodes are latency-bound (benchmarks/checkpoint_batching.py;
    # on CPU it gains nothing).
    deferred: bool = False


# The evaluation sampler is the diffusion package's `SamplingConfig` itself, with two run
# defaults: `method: auto` (the agent's own: DPM-Solver for EDP, DDPM for Diffusion-QL; resolved
# by `run.setup.eval_sampling`) and EAS over 50 candidates (Alg. 2). Its other defaults are the
# sampler's, so one edit there switches the evaluation sampler of every CLI, `agent.act`'s and the
# critic's target sampler (EDPConfig.sampling) together.
RUN_SAMPLING = SamplingConfig(method="auto", num_candidates=50)
# The sampler of a stored config that predates these keys (`RunConfig.from_stored`).
_STORED_SAMPLING = {"spacing": "time_uniform", "t_end": 1e-3, "clip_denoised": True}


@dataclasses.dataclass(frozen=True)
class ParallelSection:
    """How the work is split over devices (`mjx_edp.parallel`); not part of a run's identity: a
    run resumes on another device count with the same results."""

    devices: int | None = None  # None -> every visible device (of every process)
    # Several hosts: one process per host, started with `jax.distributed.initialize` when any of
    # these is set (or `distributed=true`: detected from SLURM / Open MPI / ...).
    distributed: bool = False
    coordinator_address: str | None = None  # "host:port" of process 0
    num_processes: int | None = None
    process_id: int | None = None

    @property
    def wants_distributed(self) -> bool:
        return self.distributed or any(
            v is not None for v in (self.coordinator_address, self.num_processes, self.process_id)
        )


@dataclasses.dataclass(frozen=True)
class RunConfig:
    env: EnvSection = EnvSection()
    algo: AlgoSection = AlgoSection()
    train: TrainSection = TrainSection()
    eval: EvalSection = EvalSection()
    sampling: SamplingConfig = RUN_SAMPLING
    parallel: ParallelSection = ParallelSection()
    dataset: str | None = None  # D4RL-style name; None -> the env's default
    dataset_path: str | None = None  # D4RL HDF5 file or Minari dataset directory
    seed: int = 0
    num_seeds: int = 1
    run_dir: str | None = None  # None -> a new directory under `runs_root`
    runs_root: str = "runs"
    name: str | None = None  # run_dir = runs_root/name when run_dir is not given
    progress: bool = True

    # ---------------------------------------------------------------- conversion

    @classmethod
    def from_dict(cls, tree: dict[str, Any]) -> RunConfig:
        """Build from a plain nested dict (Hydra's composed config), rejecting unknown keys."""
        return _build(cls(), tree, "")

    @classmethod
    def from_stored(cls, tree: dict[str, Any]) -> RunConfig:
        """`from_dict` of a config a run or a summary recorded. One written when the agent's fields
        were `algo.hidden`, `algo.batch_size` and `algo.overrides.*` reads as those `algo.*`
        fields. One written before
        `sampling.spacing` and `sampling.t_end` were keys ran with the sampler of that time,
        time-uniform steps ending at 1e-3, and one written before `sampling.clip_denoised` clipped:
        it keeps that sampler whatever the defaults are now. One resolved on an accelerator before `eval.policy_block` stayed None there recorded a block of all
        its `eval.episodes`: that is no block, for any episode count (how the episodes are
        batched, never which ones)."""
        algo = tree.get("algo")
        if isinstance(algo, dict) and "overrides" in algo:  # before algo.FIELD keys
            sets = {k: algo[k] for k in ("hidden", "batch_size") if algo.get(k) is not None}
            tree = {**tree, "algo": {"name": algo.get("name", "auto"), **algo["overrides"], **sets}}
        sampling = tree.get("sampling")
        if isinstance(sampling, dict):
            tree = {**tree, "sampling": {**_STORED_SAMPLING, **sampling}}
        ev = tree.get("eval")
        if isinstance(ev, dict) and ev.get("policy_block") == ev.get("episodes", object()):
            tree = {**tree, "eval": {**ev, "policy_block": None}}
        return cls.from_dict(tree)

    def with_sampling(self, **overrides: Any) -> RunConfig:
        """The same run with `sampling.*` fields replaced (evaluation variants)."""
        return dataclasses.replace(self, sampling=dataclasses.replace(self.sampling, **overrides))

    def to_dict(self) -> dict[str, Any]:
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        d["algo"] = {"name": d["algo"]["name"], **d["algo"]["params"]}  # flat, as the CLIs set it
        return d

    @property
    def env_spec(self) -> EnvSpec:
        return env_spec(self.env.name)

    @property
    def family(self) -> str:
        return self.env_spec.family

    def resolve(self) -> RunConfig:
        """Fill the defaults that depend on other keys and validate; idempotent."""
        self.validate_basic()
        dataset = self.dataset
        if dataset is None and self.dataset_path is None:
            dataset = self.env_spec.default_dataset
        algo = self.algo
        if algo.name == "auto":
            algo = dataclasses.replace(algo, name=self.agent_name)
        ev = self.eval
        if ev.backend == "auto":
            ev = dataclasses.replace(ev, backend="c" if jax.default_backend() == "cpu" else "mjx")
        if ev.policy_block is None and jax.default_backend() == "cpu":
            # On accelerators it stays None: every evaluation's episodes in one call, whatever
            # their count (a block of `eval.episodes` would split the 100-episode evaluations of
            # the long protocol into blocks, one compacted stage each: minutes of compile).
            ev = dataclasses.replace(ev, policy_block=25)
        train = self.train
        chunk = fitting_chunk(train.chunk, self.chunk_intervals())
        if chunk != train.chunk:
            log.info(
                "train.chunk=%d -> %d: the largest chunk that divides eval.every, "
                "train.checkpoint_every and train.steps (%s)",
                train.chunk,
                chunk,
                ", ".join(str(n) for n in self.chunk_intervals()),
            )
            train = dataclasses.replace(train, chunk=chunk)
        out = dataclasses.replace(self, dataset=dataset, algo=algo, train=train, eval=ev)
        out.validate_resolved()
        return out

    @property
    def agent_name(self) -> str:
        """`algo.name`, with `auto` read as the paper's agent for the env's family."""
        return DEFAULT_AGENT[self.family] if self.algo.name == "auto" else self.algo.name

    def chunk_intervals(self) -> tuple[int, int, int]:
        """The step counts a chunk must divide: the loop evaluates every `eval.every` updates,
        checkpoints every `train.checkpoint_every` (default: eval.every) and stops at
        `train.steps`, each between two compiled chunks."""
        every = self.train.checkpoint_every or self.eval.every
        return (self.eval.every, every, self.train.steps)

    # ---------------------------------------------------------------- validation

    def validate_basic(self) -> None:
        _choice("env.name", self.env.name, env_names())
        _choice("algo.name", self.algo.name, ("auto",) + agent_names())
        _choice("eval.backend", self.eval.backend, ("auto", "mjx", "c"))
        validate_sampling("sampling.", self.sampling, auto=True)
        for key, value in (
            ("train.steps", self.train.steps),
            ("train.chunk", self.train.chunk),
            ("eval.every", self.eval.every),
            ("eval.episodes", self.eval.episodes),
            ("num_seeds", self.num_seeds),
        ):
            _positive(key, value)
        self.validate_algo()
        for key, value in (
            ("env.episode_length", self.env.episode_length),
            ("train.checkpoint_every", self.train.checkpoint_every),
            ("train.keep_checkpoints", self.train.keep_checkpoints),
            ("eval.policy_block", self.eval.policy_block),
        ):
            if value is not None:
                _positive(key, value)
        self.validate_parallel()
        if self.eval.backend == "c" and jax.default_backend() != "cpu":
            raise ConfigError("eval.backend=c runs MuJoCo C on the host: use it on CPU only")

    def validate_algo(self) -> None:
        """`algo.*`: fields of the agent's config class, of its types."""
        self.agent_params()

    def agent_params(self) -> dict[str, Any]:
        """`algo.*` as the fields of the agent's config class, checked against their types: lists
        as tuples, and a config field of its own (EDPConfig.sampling, the critic's target
        sampler) built over the preset's value from the fields given."""
        name = self.agent_name
        cls = agent_spec(name).config_class
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(self.algo.params) - set(fields))
        if unknown:
            raise ConfigError(
                f"unknown key(s) {['algo.' + k for k in unknown]} for {name} "
                f"({cls.__name__}); valid: {['algo.' + k for k in ('name', *fields)]}"
            )
        out, preset = {}, None
        for key, value in self.algo.params.items():
            if dataclasses.is_dataclass(fields[key].default):
                if preset is None:
                    preset = agent_spec(name).config(self.family)
                prefix = f"algo.{key}."
                value = _build(getattr(preset, key), _nested(f"algo.{key}", value), prefix)
                if isinstance(value, SamplingConfig):
                    validate_sampling(prefix, value, auto=False)
            else:
                check_type(f"algo.{key}", value, fields[key].type)
                value = tuple(value) if isinstance(value, list) else value
            out[key] = value
        hidden = out.get("hidden")
        if hidden is not None:
            if len(hidden) == 0 or any(int(h) <= 0 for h in hidden):
                raise ConfigError(f"algo.hidden={list(hidden)}: positive layer widths")
            out["hidden"] = tuple(int(h) for h in hidden)
        if out.get("batch_size") is not None:
            _positive("algo.batch_size", out["batch_size"])
        return out

    def validate_parallel(self) -> None:
        """The `parallel` keys alone; touches no device (it runs before jax.distributed)."""
        p = self.parallel
        for key in ("devices", "num_processes"):
            if getattr(p, key) is not None:
                _positive(f"parallel.{key}", getattr(p, key))
        if p.process_id is not None and not 0 <= p.process_id < (p.num_processes or 1 << 30):
            raise ConfigError(
                f"parallel.process_id={p.process_id}: must be in [0, parallel.num_processes)"
            )

    def validate_resolved(self) -> None:
        spec = catalog.dataset_spec(self.dataset) if self.dataset else None
        if spec is None and self.dataset_path is None:
            raise ConfigError(
                f"unknown dataset {self.dataset!r}; valid: {', '.join(catalog.datasets())}"
                " (or give dataset_path=FILE)"
            )
        if spec is not None and spec.env != self.env.name:
            raise ConfigError(
                f"dataset {spec.name!r} is for env '{spec.env}', not env={self.env.name}"
            )

    @property
    def maze(self) -> str | None:
        spec = catalog.dataset_spec(self.dataset or "")
        if not self.env_spec.has_maze:
            return None
        return spec.maze if spec and spec.maze else self.env_spec.config().maze  # umaze

    def identity(self) -> dict[str, Any]:
        """What must match for a run directory to be resumed by this config: everything but the
        length of the run, the machine-dependent evaluation settings, and how it is shown."""
        d = self.to_dict()
        d["train"].pop("steps")
        d["train"].pop("keep_checkpoints")  # what is kept on disk, not what is trained
        d["eval"].pop("backend")  # how evaluation runs (C on CPU, MJX on GPU), not what it is
        d["eval"].pop("policy_block")
        d["eval"].pop("compact")  # how the episodes are batched, not which ones
        d["eval"].pop("deferred")  # when the checkpoints are evaluated, not how
        for key in ("run_dir", "runs_root", "name", "progress", "parallel"):
            d.pop(key)
        return d


def fitting_chunk(chunk: int, intervals) -> int:
    """The largest divisor of every one of `intervals` (positive step counts) that is at most
    `chunk`: `chunk` itself when it divides them all."""
    common = 0
    for n in intervals:
        common = math.gcd(common, int(n))
    if common <= chunk:
        return common
    best = 1
    for d in range(1, math.isqrt(common) + 1):
        if common % d == 0:
            best = max([best] + [c for c in (d, common // d) if c <= chunk])
    return best


def parse_override(arg: str) -> tuple[str, Any]:
    """`key=value` -> (key, value), read with Hydra's override grammar: what the training CLI
    does with its arguments, so `true`, `1e-3`, `null`, `[64,64]` and quoting mean the same in
    every CLI (`python -m mjx_edp.eval`, the experiments runner's `--set`). `a,b` (Hydra's sweep
    form) is the list [a, b] here."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import OverrideParseException

    try:
        (o,) = OverridesParser.create().parse_overrides([arg])
    except OverrideParseException as e:
        why = [x for x in str(e).splitlines() if x.strip() and not x.startswith(("Error", "See"))]
        raise ConfigError(f"argument {arg!r}: {'; '.join(why) or 'not key=value'}") from None
    if o.type.name != "CHANGE" or o.package is not None:
        raise ConfigError(f"argument {arg!r}: write key=value, without + or ~")
    return o.key_or_group, list(o.sweep_iterator()) if o.is_sweep_override() else o.value()


def _choice(key: str, value: Any, valid) -> None:
    if value not in valid:
        raise ConfigError(f"{key}={value!r} is not valid; choose from {list(valid)}")


def _positive(key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{key}={value!r}: must be a positive integer")


def _build(default, tree: dict[str, Any] | None, prefix: str):
    """`default` (a config dataclass instance) with the keys of `tree` replaced, recursively: a
    section keeps its own defaults where they differ from its class's (`RUN_SAMPLING`)."""
    tree = dict(tree or {})
    if isinstance(default, AlgoSection):
        return _build_algo(default, tree)
    fields = {f.name: f for f in dataclasses.fields(default)}
    unknown = sorted(set(tree) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {[prefix + k for k in unknown]}; valid: {[prefix + k for k in fields]}"
        )
    kw = {}
    for name, value in tree.items():
        current = getattr(default, name)
        if dataclasses.is_dataclass(current):
            if value is not None and not isinstance(value, dict):
                raise ConfigError(f"{prefix}{name} must be a group of keys, got {value!r}")
            kw[name] = _build(current, value, f"{prefix}{name}.")
        else:
            check_type(f"{prefix}{name}", value, fields[name].type)
            kw[name] = value
    return dataclasses.replace(default, **kw)


def _build_algo(default: AlgoSection, tree: dict[str, Any]) -> AlgoSection:
    """The flat `algo` tree: `name` and the agent's config fields (checked by `validate_algo`,
    which knows the agent). A list becomes a tuple (config fields are hashable: `hidden`); Hydra's
    "???" (a field its `algo` group lists but the command did not set) is no value."""
    name = tree.pop("name", default.name)
    check_type("algo.name", name, "str")
    params = dict(default.params)
    for key, value in tree.items():
        if isinstance(value, Mapping):  # a nested config's fields (algo.sampling.method=...)
            value = {k: v for k, v in value.items() if v != "???"}
            if not value:
                continue
            value = {**params.get(key, {}), **value}
        if value == "???":
            continue
        params[key] = tuple(value) if isinstance(value, list) else value
    return AlgoSection(name, params)


_TYPES = {"int": int, "float": (int, float), "str": str, "bool": bool}


def _nested(key: str, value: Any) -> dict:
    """An agent config's own config field set from a CLI: a mapping of its fields."""
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}={value!r}: set its fields, {key}.FIELD=VALUE")
    return dict(value)


def validate_sampling(prefix: str, s: SamplingConfig, auto: bool) -> None:
    """A sampler's values (`sampling.` for the evaluation, `algo.sampling.` for the critic's
    target action, which has no `auto`: the agent's own is the preset)."""
    _choice(f"{prefix}method", s.method, (("auto",) if auto else ()) + SAMPLING_METHODS)
    _choice(f"{prefix}spacing", s.spacing, SAMPLING_SPACINGS)
    _choice(f"{prefix}order", s.order, (1, 2, 3))
    _positive(f"{prefix}nfe", s.nfe)
    _positive(f"{prefix}num_candidates", s.num_candidates)
    if not 0.0 <= s.init_noise_scale <= 1.0:
        raise ConfigError(f"{prefix}init_noise_scale={s.init_noise_scale}: must be in [0, 1]")
    if s.policy_scale <= 0:
        raise ConfigError(f"{prefix}policy_scale={s.policy_scale}: must be > 0")
    if not 0.0 < s.t_end < 1.0:
        raise ConfigError(f"{prefix}t_end={s.t_end}: must be in (0, 1)")


def check_type(key: str, value: Any, annotation: str) -> None:
    """The scalar annotations used above ("int", "float | None", ...), checked at the boundary."""
    names = [a.strip() for a in str(annotation).split("|")]
    if value is None:
        if "None" not in names:
            raise ConfigError(f"{key}=null: a value is required")
        return
    wanted = tuple(t for n in names if n in _TYPES for t in np_flat(_TYPES[n]))
    if not wanted:
        return
    if isinstance(value, bool) and bool not in wanted:
        raise ConfigError(f"{key}={value!r}: expected {' or '.join(names)}")
    if not isinstance(value, wanted):
        raise ConfigError(f"{key}={value!r}: expected {' or '.join(names)}")


def np_flat(t):
    return t if isinstance(t, tuple) else (t,)
