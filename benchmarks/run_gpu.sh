#!/usr/bin/env bash
# The GPU benchmark set, as run on one H100/H200 (JSON results under ${OUT:-benchmarks/results},
# each step's printed report under $OUT/logs, for reading: the logs are not committed).
#   OUT=/some/dir bash benchmarks/run_gpu.sh [bench|gen|batching|determinism|cache|compaction|quick|all]
# `bench` (train_step, env throughput, evaluation) takes under 10 minutes with an empty
# compilation cache; every step runs under its own `timeout` (seconds, the second argument of
# `run`), so one slow compile cannot hold up the rest. `gen` is the 1M-transition generation
# benchmark plus grouped training (3 datasets x 3 seeds in one program vs one 3-seed run;
# EDP-TD3 with diffusion BC in one program vs two). Copy the JSON into benchmarks/results/ and
# run `python scripts/speed_tables.py` (it rewrites docs/benchmarks.md).
set -u
PART=${1:-all}
OUT=${OUT:-benchmarks/results}
mkdir -p "$OUT/logs"
export PYTHONUNBUFFERED=1
nvidia-smi -L || true
run() {  # run NAME TIMEOUT_S ARGS...: log to $OUT/logs/NAME.log
  local name=$1 limit=$2; shift 2
  timeout "$limit" python3 "$@" 2>&1 | tee "$OUT/logs/$name.log"
}
# EDP-TD3 with XLA's CUDA-graph command buffers extended to the scan's while loop: a separate
# process (XLA reads its flags once), compared with train_step_gpu.json's EDP-TD3 from the same
# machine.   run_cmdbuf TIMEOUT_S
run_cmdbuf() {
  XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" \
    run train_step_gpu_cmdbuf "$1" benchmarks/train_step.py --agents EDP-TD3 --chunks 3 \
    --out "$OUT/train_step_gpu_cmdbuf.json"
}
# Training updates: train_step_gpu.json times all five agents for one run; train_step_gpu_seeds.json
# EDP-TD3 and TD3+BC with 32 seeds vmapped, plus lax.scan unroll 4 (unroll 4 compiles ~3x longer;
# on an H100 it ran at 0.88x, command buffers at 1.00x).
train_steps() {  # train_steps TIMEOUT_ALL TIMEOUT_SEEDS
  run train_step_gpu "$1" benchmarks/train_step.py --chunks 3 --out "$OUT/train_step_gpu.json"
  run train_step_gpu_seeds "$2" benchmarks/train_step.py --agents EDP-TD3,TD3+BC --num-seeds 32 \
    --chunks 3 --unroll 4 --out "$OUT/train_step_gpu_seeds.json"
}
if [ "$PART" = bench ] || [ "$PART" = all ]; then
  train_steps 90 120
  run env_throughput_gpu_hopper 60 benchmarks/env_throughput.py --envs hopper \
    --batch-sizes 16384 --steps 100 --seconds 2 --native-steps 1000 \
    --out "$OUT/env_throughput_gpu_hopper.json"
  run env_throughput_gpu_antmaze 120 benchmarks/env_throughput.py --envs ant_maze_large \
    --batch-sizes 16384 --steps 100 --seconds 2 --native-steps 500 \
    --out "$OUT/env_throughput_gpu_antmaze.json"
  run eval_throughput_gpu 100 benchmarks/eval_throughput.py --horizon 1000 --episodes 1000 \
    --sequential-steps 200 --repeats 1 --out "$OUT/eval_throughput_gpu.json"
  run_cmdbuf 45
fi
if [ "$PART" = quick ]; then  # the headline figures only: under 5 minutes, empty compilation cache
  train_steps 100 100
  run eval_throughput_gpu 100 benchmarks/eval_throughput.py --horizon 1000 --episodes 1000 \
    --sequential-steps 200 --repeats 1 --out "$OUT/eval_throughput_gpu.json"
fi
# Deferred evaluation (`--deferred-eval`): a grouped EDP-TD3 row's 10 checkpoints x 9 runs x 100
# episodes evaluated as the loop does (10 programs) and in one; 200-step episodes (steady state).
if [ "$PART" = batching ] || [ "$PART" = all ]; then
  run checkpoint_batching_gpu 240 benchmarks/checkpoint_batching.py --runs 3 --horizon 200 \
    --out "$OUT/checkpoint_batching_gpu.json"
fi
# Bitwise reproducibility of MJX rollouts (two identical calls) with and without XLA's
# deterministic ops, 300 episodes x 1000 steps per env (two processes: ~6 compiles of ~45 s).
if [ "$PART" = determinism ] || [ "$PART" = all ]; then
  run determinism_gpu 420 benchmarks/determinism.py --horizon 1000 --out "$OUT/determinism_gpu.json"
fi
if [ "$PART" = gen ] || [ "$PART" = all ]; then
  # each case compiles ~60 s with an empty compilation cache; the JSON is written after every case
  run generate_throughput_gpu 300 benchmarks/generate_throughput.py --transitions 1000000 \
    --num-envs 4096 --backend mjx --baseline-backend c --baseline-transitions 200000 \
    --cases hopper:mlp,ant_maze:antmaze --out "$OUT/generate_throughput_gpu.json"
  run grouped_training_gpu 240 benchmarks/grouped_training.py --with-diffusion-bc \
    --out "$OUT/grouped_training_gpu.json"
fi
# XLA's persistent compilation cache on the runner's batched evaluations: 2 programs of one
# structure (an EDP-TD3 run's 10 checkpoints x 3 seeds, as the ablation cells), each way in a
# fresh process (4 ways x 2 compiles of ~40 s on an H100).
if [ "$PART" = cache ] || [ "$PART" = all ]; then
  run compile_cache_gpu_walker2d 450 benchmarks/compile_cache.py --env walker2d --programs 2 \
    --checkpoints 10 --seeds 3 --episodes 100 --horizon 1000 \
    --out "$OUT/compile_cache_gpu_walker2d.json"
fi
# Evaluation compaction on a GPU (on by default only where policy blocks are used, the CPU):
# 1000 episodes of drawn lengths (Exp(200) in a 1000-step loop) in blocks of 250, one batch vs
# stages of whole blocks (1000 -> 500 -> 250) and with the sub-block ones (-> 125 -> 63) (not yet
# run on a GPU).
if [ "$PART" = compaction ] || [ "$PART" = all ]; then
  run eval_compaction_gpu 300 benchmarks/eval_compaction.py --episodes 1000 --policy-block 250 \
    --out "$OUT/eval_compaction_gpu.json"
fi
