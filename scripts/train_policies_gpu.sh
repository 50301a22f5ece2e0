#!/usr/bin/env bash
# Train every behaviour policy at once on one GPU, each under a wall-clock budget, so the whole
# set fits one 10-minute GPU job (the four runs are small and latency-bound: sharing the card
# costs each far less than running them one after another).
#   OUT=/some/dir bash scripts/train_policies_gpu.sh [SAC_SECONDS] [PPO_SECONDS] [RUNS]
# RUNS (default "hopper walker2d halfcheetah antmaze") picks which policies to train.
# SUCCESS_MAZES (env, default "umaze medium large"): where the ant-maze controller's success rate
# is measured at the end; set it empty to leave that to the CPU afterwards
# (`python -m mjx_edp.data.generate.antmaze_success MAZE --backend c --record`), since compiling
# the large maze on the GPU takes minutes of a 10-minute job.
# Writes $OUT/policies.tar.gz (mjx_edp/data/generate/policies/ layout) and one log per run.
# Unpack with `tar -xzf policies.tar.gz -C mjx_edp/data/generate/policies`, commit, then run
# `python scripts/dataset_table.py`. Each script records in its provenance the steps it trained
# and whether the budget stopped it.
set -u
OUT=${OUT:-/tmp/policies_out}
SAC_SECONDS=${1:-330}
PPO_SECONDS=${2:-270}
RUNS=${3:-hopper walker2d halfcheetah antmaze}
SUCCESS_MAZES=${SUCCESS_MAZES-umaze medium large}
declare -A STEPS=([hopper]=3000000 [walker2d]=5000000 [halfcheetah]=5000000)
POL=$(mktemp -d)
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.2
nvidia-smi -L || true
for run in $RUNS; do
  if [ "$run" = antmaze ]; then
    python3 -m mjx_edp.data.generate.train_antmaze --steps 200000000 --evals 40 \
      --time-budget "$PPO_SECONDS" --success-episodes 100 --success-mazes $SUCCESS_MAZES --out "$POL" 2>&1 \
      | grep --line-buffered -v warp > "$OUT/antmaze.log" &
  else
    python3 -m mjx_edp.data.generate.train_behaviour "$run" --steps "${STEPS[$run]}" \
      --snapshots 100 --expert best --time-budget "$SAC_SECONDS" --out "$POL" 2>&1 \
      | grep --line-buffered -v warp > "$OUT/$run.log" &
  fi
done
wait
tar -czf "$OUT/policies.tar.gz" -C "$POL" .
ls -la "$POL"
tail -n 3 "$OUT"/*.log
