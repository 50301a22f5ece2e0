"""Training: `python -m mjx_edp.train env=hopper [algo=edp_td3] [key=value ...]` (Hydra).

    python -m mjx_edp.train env=hopper train.steps=20000 num_seeds=4 run_dir=runs/hopper-td3
    python -m mjx_edp.train env=ant_maze dataset=antmaze-medium-play     # edp_iql by default
    python -m mjx_edp.train -m env=hopper seed=0,1,2                     # a sweep: one run each
    python -m mjx_edp.train env=hopper algo.hidden=[64,64] algo.eta=0.5

Keys (defaults in `mjx_edp.run.config.RunConfig`): env (hopper | walker2d | halfcheetah | ant_maze),
dataset (D4RL name; default `<env>-medium`, `antmaze-umaze`), dataset_path (HDF5 file or Minari
dir; `dataset` then only labels the run), algo (edp_td3 | edp_crr | edp_iql | td3bc | diffusion_ql
| diffusion_bc; default edp_iql on ant_maze, edp_td3 otherwise), algo.<field> (any field of the
agent's config class, `mjx_edp.agents.config`; unset: the preset's), seed, num_seeds (trained
together under vmap), train.steps, train.chunk (updates per compiled scan),
train.checkpoint_every, train.keep_checkpoints,
eval.every, eval.episodes (100), eval.backend (auto: MuJoCo C on CPU, MJX on GPU), eval.at_start,
eval.deferred (checkpoints only; `python -m mjx_edp.eval run=DIR` evaluates them after),
env.episode_length, sampling.<field> (the evaluation sampler: every field of
`diffusion.samplers.SamplingConfig`; method `auto` = the agent's own, num_candidates 50),
run_dir / name / runs_root, progress. The paper-length run is
`train.steps=2000000 eval.every=10000` (locomotion) or `train.steps=1000000` (ant-maze).

Sweeps (`-m`): leave run_dir unset (every job gets a new directory under runs_root) or name
the jobs from the swept keys, e.g. `name='hopper-s${seed}'`; one run_dir for all jobs would make
the second job refuse the first job's directory.

Run directories and resuming: see `mjx_edp/run/rundir.py` (same run_dir/name + same config -> resume from the
last checkpoint; a new run never reuses an old directory). Contents: config.json, metrics.jsonl,
tensorboard/, learning_curve.png, run_info.json, checkpoints/<step>/ (orbax).
`mjx_edp.run.checkpoint.load_policy(path)` returns a trained policy.

Several datasets of one env in one compiled program: `mjx_edp.experiments.group.train_group(
[cfg_a, cfg_b, ...])` (the experiments runner's `--group-datasets`), each run in its own
directory as above.
"""
