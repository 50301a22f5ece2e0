"""Cross-check in Gymnasium's MuJoCo C environments (`Hopper-v4`, `Walker2d-v4`, `HalfCheetah-v4`,
the gym-v2 tasks D4RL used): the authors' way of evaluating — one env stepped in Python, one
jitted policy call (with EAS) per step. Used by `python -m mjx_edp.eval eval.backend=gymnasium` and by
`benchmarks/eval_throughput.py` as the sequential baseline."""

from __future__ import annotations

import time
import warnings

import jax
import numpy as np

from mjx_edp.envs.spec import SPECS

GYM_IDS = {n: s.gym_id for n, s in SPECS.items() if s.gym_id}  # the envs' registrations


def make_gym_env(env_name: str, episode_length: int):
    import gymnasium

    if env_name not in GYM_IDS:
        raise ValueError(f"backend=gymnasium covers {sorted(GYM_IDS)}, not {env_name!r}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return gymnasium.make(GYM_IDS[env_name], max_episode_steps=episode_length)


def gym_rollouts(
    env_name: str,
    episode_length: int,
    act_fn,
    agent_state,
    sampling,
    episodes: int,
    seed: int = 0,
    max_env_steps: int | None = None,
) -> dict:
    """Sequential episodes; `act_fn(state, obs[None], key, sampling)` jitted once. Stops early
    (counting whole steps done) when `max_env_steps` is reached, for timing runs."""
    env = make_gym_env(env_name, episode_length)
    policy = jax.jit(lambda s, o, k: act_fn(s, o[None], k, sampling)[0])
    key = jax.random.PRNGKey(seed)
    obs, _ = env.reset(seed=seed)
    np.asarray(policy(agent_state, np.asarray(obs, np.float32), key))  # compile outside the clock
    frozen = bool(sampling is not None and sampling.episode_noise)  # one key per episode
    returns, lengths, blown, steps = [], [], 0, 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        ret, n = 0.0, 0
        if frozen:
            key, k = jax.random.split(key)
        while True:
            if not frozen:
                key, k = jax.random.split(key)
            a = np.asarray(policy(agent_state, np.asarray(obs, np.float32), k), np.float64)
            obs, r, term, trunc, _ = env.step(np.clip(a, -1, 1))
            n += 1
            steps += 1
            if not (np.all(np.isfinite(obs)) and np.isfinite(r)):
                blown += 1
                break
            ret += float(r)
            if term or trunc or (max_env_steps and steps >= max_env_steps):
                break
        returns.append(ret)
        lengths.append(n)
        if max_env_steps and steps >= max_env_steps:
            break
    seconds = time.perf_counter() - t0
    env.close()
    return {
        "returns": np.asarray(returns),
        "lengths": np.asarray(lengths),
        "blown_up": blown,
        "env_steps": steps,
        "seconds": seconds,
    }


def agreement(mjx_scores: np.ndarray, gym_scores: np.ndarray) -> dict:
    """Difference of mean normalized scores and its z-score under independent sampling."""
    a, b = np.asarray(mjx_scores, np.float64).ravel(), np.asarray(gym_scores, np.float64).ravel()
    se = (
        np.sqrt(a.var(ddof=1) / max(len(a), 1) + b.var(ddof=1) / max(len(b), 1))
        if min(len(a), len(b)) > 1
        else np.nan
    )
    diff = float(a.mean() - b.mean())
    z = (
        float(abs(diff) / se)
        if se and np.isfinite(se) and se > 0
        else (0.0 if diff == 0 else float("inf"))
    )
    return {
        "mjx_mean": float(a.mean()),
        "mjx_std": float(a.std()),
        "gym_mean": float(b.mean()),
        "gym_std": float(b.std()),
        "difference": diff,
        "standard_error": float(se),
        "z": z,
        "agree": bool(z <= 3.0),
    }
