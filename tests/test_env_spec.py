"""One registration per env (`mjx_edp.envs.spec`): each spec matches its model, keeps the D4RL
numbers (Fu et al. 2020) and dataset names exactly, and the modules that read the specs do not
go back to comparing env names."""

import re
from pathlib import Path

import jax
import pytest

from mjx_edp import envs
from mjx_edp.data import catalog, registry, scores
from mjx_edp.envs.spec import FAMILIES, SPECS, env_names, env_spec
from mjx_edp.eval.gym_check import GYM_IDS
from mjx_edp.experiments import tables
from mjx_edp.run.config import RunConfig

# The constants the specs replaced, as they were.
REF_SCORES = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
    "ant_maze": (0.0, 1.0),
}
SHAPES = {"hopper": (11, 3), "walker2d": (17, 6), "halfcheetah": (17, 6), "ant_maze": (29, 8)}
QUALITIES = ("random", "medium", "medium-replay", "medium-expert", "expert")
VARIANTS = (
    "umaze",
    "umaze-diverse",
    "medium-play",
    "medium-diverse",
    "large-play",
    "large-diverse",
)


def test_registered_envs_and_families():
    assert env_names() == ("hopper", "walker2d", "halfcheetah", "ant_maze")
    assert env_names("locomotion") == ("hopper", "walker2d", "halfcheetah")
    assert env_names("antmaze") == ("ant_maze",)
    assert FAMILIES == ("locomotion", "antmaze")
    assert {n: s.family for n, s in SPECS.items()} == {
        "hopper": "locomotion",
        "walker2d": "locomotion",
        "halfcheetah": "locomotion",
        "ant_maze": "antmaze",
    }
    with pytest.raises(ValueError, match="unknown env 'antmaze'"):
        envs.make("antmaze")  # aliases are for score lookups only
    assert env_spec("antmaze", aliases=True) is env_spec("ant_maze")


@pytest.mark.parametrize("name", list(SHAPES))
def test_spec_matches_model(name):
    spec = env_spec(name)
    env = envs.make(name, backend="c")
    assert (int(env.observation_size), int(env.action_size)) == (spec.obs_dim, spec.act_dim)
    assert (spec.obs_dim, spec.act_dim) == SHAPES[name]
    assert isinstance(env.unwrapped.config, type(spec.config()))
    state = env.reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (spec.obs_dim,)
    assert ("upside_down" in state.metrics) == spec.tracks_flips
    assert ("goal" in state.info) == spec.goal_conditioned
    assert hasattr(env.unwrapped, "maze") == spec.has_maze


def test_reference_scores_unchanged():
    assert scores.REF_SCORES == REF_SCORES
    for name, ref in REF_SCORES.items():
        assert env_spec(name).ref_scores == ref
        assert scores.ref_scores(name) == ref
    assert scores.ref_scores("antmaze") == REF_SCORES["ant_maze"]
    assert scores.ref_scores("half_cheetah") == REF_SCORES["halfcheetah"]
    with pytest.raises(KeyError):
        scores.ref_scores("humanoid")


def test_dataset_names_and_specs_unchanged():
    expected = {}
    for env in ("hopper", "walker2d", "halfcheetah"):
        for q in QUALITIES:
            name = f"{env}-{q}"
            files = (f"{env}_{q.replace('-', '_')}-v2.hdf5", f"{name}-v2.hdf5", f"{name}.hdf5")
            expected[name] = (env, None, files, f"mujoco/{env}/{q}")
    for v in VARIANTS:
        name = f"antmaze-{v}"
        files = (catalog._ANTMAZE_D4RL_FILE[v], f"{name}-v2.hdf5", f"{name}.hdf5")
        expected[name] = ("ant_maze", v.split("-")[0], files, f"D4RL/antmaze/{v}")
    got = {n: (s.env, s.maze, s.d4rl_files, s.minari_id) for n, s in catalog.datasets().items()}
    assert list(got) == list(expected) and got == expected
    for name, spec in SPECS.items():
        assert spec.datasets == tuple(d for d, e in expected.items() if e[0] == name)
    assert [env_spec(n).default_dataset for n in SHAPES] == [
        "hopper-medium",
        "walker2d-medium",
        "halfcheetah-medium",
        "antmaze-umaze",
    ]
    assert registry.LOCOMOTION_QUALITIES == QUALITIES and registry.ANTMAZE_VARIANTS == VARIANTS
    assert tables.ANTMAZE_DATASETS == tuple(f"antmaze-{v}" for v in VARIANTS)
    assert tables.LOCOMOTION_ENVS == ("hopper", "walker2d", "halfcheetah")


def test_derived_views():
    assert list(catalog.ENVS) == list(SHAPES)
    for name, (obs, act) in SHAPES.items():
        e = catalog.ENVS[name]
        assert (e.name, e.obs_dim, e.act_dim) == (name, obs, act)
        assert e.terminals_end_episodes == (name != "ant_maze")
    assert GYM_IDS == {
        "hopper": "Hopper-v4",
        "walker2d": "Walker2d-v4",
        "halfcheetah": "HalfCheetah-v4",
    }
    for name in SHAPES:
        cfg = RunConfig.from_dict({"env": {"name": name}})
        assert cfg.family == env_spec(name).family
    assert RunConfig.from_dict({"env": {"name": "ant_maze"}}).maze == "umaze"
    assert RunConfig.from_dict({"env": {"name": "hopper"}}).maze is None


# No module compares an env name to a literal: it reads an `EnvSpec` field instead.
ROOT = Path(__file__).resolve().parents[1] / "mjx_edp"
# Every module outside envs/ but the agents' presets, which are keyed by Table 3's hyper-parameter
# family ("locomotion" / "antmaze"), not by env.
CONVERTED = tuple(
    str(p.relative_to(ROOT))
    for p in sorted(ROOT.rglob("*.py"))
    if p.relative_to(ROOT).parts[0] != "envs"
    and p.relative_to(ROOT).as_posix() != "agents/config.py"
)
# ... and those that held per-env tables now derived from the specs: no env-name literal at all.
NO_ENV_LITERALS = (
    "data/registry.py",
    "data/scores.py",
    "eval/gym_check.py",
    "experiments/tables.py",
    "data/generate/train_behaviour.py",
)
_ENV = r"""["'](?:ant_maze|hopper|walker2d|halfcheetah|half_cheetah)["']"""
_NAME = r"""["'](?:ant_maze|antmaze|hopper|walker2d|halfcheetah|half_cheetah)["']"""  # + prefix
COMPARISON = re.compile(
    rf"(?:==|!=)\s*{_NAME}|{_NAME}\s*(?:==|!=)|\bin\s*\(\s*{_NAME}|startswith\(\s*{_NAME}"
)


@pytest.mark.parametrize("module", CONVERTED)
def test_no_env_name_comparisons(module):
    text = (ROOT / module).read_text()
    assert not COMPARISON.findall(text), f"{module}: compare an EnvSpec field, not an env name"
    if module in NO_ENV_LITERALS:
        code = re.sub(r'"""[\s\S]*?"""', "", text)  # docstrings may name envs
        assert not re.findall(_ENV, code), f"{module}: read the env names from the specs"


def test_config_groups_are_the_registries():
    """Hydra's `env=NAME` and `algo=NAME` choices are the registered envs and agents (with
    `algo=auto`), built when the CLI starts; an `algo=NAME` node lists its config's fields."""
    from hydra.core.config_store import ConfigStore

    from mjx_edp.agents.spec import agent_names
    from mjx_edp.conf import UNSET, algo_node, register_base

    register_base()
    store = ConfigStore.instance()
    names = lambda group: sorted(n.removesuffix(".yaml") for n in store.list(group))  # noqa: E731
    assert names("env") == sorted(SPECS)
    assert names("algo") == sorted(("auto", *agent_names()))
    node = algo_node("td3bc")
    assert node["name"] == "td3bc" and node["alpha"] == UNSET and "eta" not in node
    assert not list((ROOT / "conf").glob("*/*.yaml"))  # no selector files beside the registries
