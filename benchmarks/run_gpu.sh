#!/usr/bin/env bash
# The GPU benchmark set, as run on one H100/H200 (results under ${OUT:-benchmarks/results}).
#   OUT=/some/dir bash benchmarks/run_gpu.sh
# Each step has its own time limit so one slow compile cannot starve the rest.
set -u
OUT=${OUT:-benchmarks/results}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi -L || true
timeout 200 python3 benchmarks/train_step.py --num-seeds 32 --out "$OUT/train_step_gpu.json" 2>&1 | grep -v warp | tee "$OUT/train_step_gpu.log"
timeout 200 python3 benchmarks/env_throughput.py --envs hopper --batch-sizes 4096,16384,32768 \
  --steps 100 --seconds 2 --native-steps 1000 --out "$OUT/env_throughput_gpu_hopper.json" 2>&1 | grep -v warp | tee "$OUT/env_throughput_gpu_hopper.log"
timeout 180 python3 benchmarks/env_throughput.py --envs ant_maze_bare,ant_maze_large --batch-sizes 4096,16384 \
  --steps 100 --seconds 2 --native-steps 500 --out "$OUT/env_throughput_gpu_antmaze.json" 2>&1 | grep -v warp | tee "$OUT/env_throughput_gpu_antmaze.log"
