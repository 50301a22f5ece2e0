#!/usr/bin/env bash
# The GPU benchmark set, as run on one H100/H200 (results under ${OUT:-benchmarks/results}).
#   OUT=/some/dir bash benchmarks/run_gpu.sh
# Each step has its own time limit so one slow compile cannot starve the rest; the whole set
# takes more than one 10-minute device command: run it in two calls if needed.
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
timeout 200 python3 benchmarks/eval_throughput.py --horizon 1000 --out "$OUT/eval_throughput_gpu.json" 2>&1 | grep -v warp | tee "$OUT/eval_throughput_gpu.log"
timeout 150 python3 benchmarks/generate_throughput.py --transitions 1000000 --num-envs 4096 --backend mjx \
  --out "$OUT/generate_throughput_gpu.json" 2>&1 | grep -v warp | tee "$OUT/generate_throughput_gpu.log"
