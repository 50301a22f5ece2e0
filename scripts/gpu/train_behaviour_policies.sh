#!/usr/bin/env bash
# Train every behaviour policy at once on one GPU, each under a wall-clock budget (the four runs
# are small and latency-bound: sharing the card costs each far less than running them one after
# another).
#   OUT=/some/dir bash scripts/gpu/train_behaviour_policies.sh [SAC_SECONDS] [PPO_SECONDS] [RUNS]
# RUNS (default "hopper walker2d halfcheetah antmaze") picks which policies to train.
# `antmaze` trains one more segment of the resumable controller run
# (scripts/gpu/train_antmaze_controller.sh: its files land in $OUT/antmaze/; its success rates
# are measured on the CPU afterwards). The cost of sharing, on one H100 (2026-12-15):
# halfcheetah's SAC made 310k steps in 336 s beside the ant's PPO (5.2M steps in 449 s), far
# from the ~1.5M steps its expert needs.
# Writes $OUT/policies.tar.gz (mjx_edp/data/generate/policies/ layout) and one log per run.
# Unpack with `tar -xzf policies.tar.gz -C mjx_edp/data/generate/policies`, commit, then run
# `python scripts/dataset_table.py`. Each script records in its provenance the steps it trained
# and whether the budget stopped it.
set -u
OUT=${OUT:-/tmp/policies_out}
SAC_SECONDS=${1:-330}
PPO_SECONDS=${2:-270}
RUNS=${3:-hopper walker2d halfcheetah antmaze}
declare -A STEPS=([hopper]=3000000 [walker2d]=5000000 [halfcheetah]=5000000)
POL=$(mktemp -d)
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.2
nvidia-smi -L || true
for run in $RUNS; do
  if [ "$run" = antmaze ]; then  # one resumable segment
    OUT="$OUT/antmaze" bash scripts/gpu/train_antmaze_controller.sh "$PPO_SECONDS" > /dev/null 2>&1 &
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
