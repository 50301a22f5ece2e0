# python -m mjx_edp.train env=hopper algo=edp_td3 train.steps=20000 seed=0 num_seeds=2
# The defaults themselves are RunConfig's (mjx_edp/run/config.py); this file only selects.
defaults:
  - base
  - env: hopper
  - algo: auto
  - _self_
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none

# Hydra writes nothing of its own: the run directory (run_dir / name / runs_root) is ours.
hydra:
  output_subdir: null
  run:
    dir: .
  sweep:
    dir: .
    subdir: .
  job:
    chdir: false
