#!/usr/bin/env bash
# Run cells of the results tables on one GPU machine within a wall-clock budget.
#   OUT=/some/dir bash scripts/gpu/run_cells.sh TABLE SECONDS STEPS [ONLY...] [+ ONLY... ...]
# e.g.  OUT=out bash scripts/gpu/run_cells.sh all 470 100000 walker2d-medium walker2d-medium-replay walker2d-medium-expert edp_td3
# (ONLY as the runner's --only: datasets, algorithms, and cells named DATASET__ALGO besides)
# 1. generates the datasets the selected cells need with MuJoCo C physics and the behaviour policy
#    on the CPU (`--backend c`, JAX_PLATFORMS=cpu: the machine's CPU cores while the GPU idles,
#    one process per dataset), and logs whether each matches docs/datasets.md's row (generation
#    is deterministic per recipe, seed and floating point; a policy run on the GPU gives another
#    sample: docs/datasets.md, *Samples and CPUs*);
# 2. runs `python -m mjx_edp.experiments run TABLE --steps STEPS --time-budget SECONDS` (datasets
#    of one env and algorithm in one program: the runner's default on a GPU) as soon as the
#    selection's own datasets are there, with the budget then left;
# 3. writes $OUT/metrics.tar.gz (the summaries under METRICS: untar it in the repository root and
#    commit) and $OUT/results.log.
# The run directories are taken to live on a scratch disk (RUNS_ROOT): the runner gets
# --stop-early, so a training group projected to end past the budget stops at once instead of
# leaving a cut run behind.
# DEFERRED=1 (the default) passes --deferred-eval: the training group only checkpoints, then all
# its checkpoints are evaluated in one batched program (the same scores; on an H200 the loop's
# evaluations were 172 of TD3+BC's 224 s, while one EAS cell's 3000 episodes took 22 s). EVAL_RESERVE
# (env, seconds) is passed as --eval-reserve: the runner keeps it out of the training's budget for
# the batched evaluation after it. Its default with DEFERRED=1 grows with the runners sharing the
# GPU, from what those evaluations of 100k-step cells (10 checkpoints x 100 episodes) took on an
# H100 and an H200 (2026-12-21/22): 120 s alone (ant-maze 6-run programs 108-138 s on an H200,
# walker2d's 9-run 67 s, a 3-run one 101 s on an H100), 260 s for two runners (197-257 s on an
# H100), 320 s for three or more (260-315 s with four); 0 without DEFERRED. A group that could not
# evaluate in time stops early, freeing the GPU for the others. At 1M steps with the long-run
# protocol (EXTRA below) they took longer (the summaries' cost.deferred_eval, load + run): EDP-TD3
# with diffusion BC, 6 runs, 169 s (halfcheetah, H100) and 234 s (hopper, H200); EDP-TD3, 6 runs
# on hopper, 197 s (H100), 9 runs on walker2d, 275 s (H100); TD3+BC 34-142 s for 3 runs, 75 s
# for 6: set EVAL_RESERVE for those.
# Measured on one H100 (2026-12-16, 100k steps x 3 seeds, deferred evaluation, warm cache): a
# TD3+BC row of 3 datasets 1:42 in all (on an H200 with the loop's evaluations: 5:00); an EDP-TD3
# row of 2 datasets 3:17-3:26, EDP-IQL 2:46; one dataset's 8 ablation cells 1:33 (hopper) - 1:59
# (walker2d); a TD3+BC + EAS cell 0:30; generating 3 halfcheetah datasets 66 s, 2 walker2d 84 s.
# On one H200's host (2026-12-25): hopper-medium and -expert side by side 95 s, then
# hopper-medium-expert from them 11 s; its EDP-TD3 cell at 100k then trained and evaluated in
# 2:36 with the evaluation compiled ahead. On one H100's host (2026-12-25): halfcheetah-medium
# (1M transitions) 112 s, halfcheetah-medium-replay beside it 47 s; TD3+BC on both at 1M steps,
# one program of 6 runs with its deferred evaluation, 531 s (3,152 it/s); hopper-medium-replay,
# -medium and -expert side by side 133 s, hopper-medium-expert from them 13 s; EDP-TD3 on
# hopper-medium-replay and -medium-expert at 1M steps, one program of 6 runs, 18:47 in all with
# its deferred evaluation (197 s). On one H200's host (2026-12-25): hopper-medium-replay, -medium
# and -expert side by side 79 s; TD3+BC on hopper-medium-replay at 1M steps, 3 runs, 5:43 in all
# with its deferred evaluation (55 s, load + run), 4,374 it/s. On one H200's host (2026-12-25):
# hopper-medium and -expert side by side, then hopper-medium-expert, 112 s; EDP-TD3 there at 1M
# steps, 3 runs, 1,729 it/s, 13:15 in all with its deferred evaluation (127 s, load + run): a
# budget of 900 s with EVAL_RESERVE=220 stopped it at 550k, so give such a cell 1,000 s or more.
# On one H200's host (2026-12-25), a fresh machine: walker2d-medium-replay 53 s; TD3+BC there at
# 1M steps, 3 runs, with a budget of 420 s (EVAL_RESERVE=70) stopped at 630k: its evaluations
# compiled ahead for 153 s beside the training (an empty compilation cache), and the projected
# end was 24 s past. Give such a cell 500 s or more on a fresh machine.
# EDP-TD3 and diffusion BC cells of one env train in one program (diffusion BC is EDP-TD3 with
# eta = 0, traced per run), e.g. ... all 480 100000 halfcheetah-medium edp_td3 diffusion_bc.
# ALSO_GENERATE (env, names): datasets for a later command, generated in the background.
# Several selections separated by "+" run as parallel runner processes on the one GPU, e.g.
#   ... locomotion 540 100000 hopper-medium hopper-medium-replay edp_iql + hopper-medium diffusion_bc
# (one program's compile on the CPU overlaps the other's training; size the budget for the sum
# of their GPU work: the GPU time-slices them). That pays for short cells only: at 1M steps two
# trainings side by side took twice as long as one after the other (docs/findings.md, section 10).
# EXTRA (env) adds runner options (a CPU smoke test: EXTRA="--eval-every 100 --episodes 2 --seeds 2
# --set train.chunk=50 --metrics /tmp/m"; the long-run protocol: EXTRA="--episodes 10
# --final-episodes 100 --one-sample"); METRICS (env) is where the summaries are (results/metrics);
# RUNS_ROOT (env) where the run directories are (~/.cache/mjx_edp/runs).
# STEPS is the one length of every cell of a table: keep it what METRICS holds.
# DETACH=1 (env) starts the same command in its own process session, its output in
# $OUT/run_cells.out, and returns at once, for a shell that does not outlive the work; every run
# ends by writing $OUT/done (its exit status), which scripts/gpu/wait_cells.sh waits for.
set -u
OUT=${OUT:-/tmp/results_out}
mkdir -p "$OUT"
if [ "${DETACH:-0}" = 1 ]; then
  rm -f "$OUT/done"
  DETACH=0 setsid nohup bash "$0" "$@" >"$OUT/run_cells.out" 2>&1 </dev/null &
  echo "started run_cells.sh (pid $!), output in $OUT/run_cells.out; wait for it with:" \
    "bash scripts/gpu/wait_cells.sh $OUT SECONDS"
  exit 0
fi
rm -f "$OUT/done"
trap 'echo $? >"$OUT/done"' EXIT
TABLE=$1
BUDGET=$2
STEPS=$3
shift 3
ONLY=("$@")
export PYTHONUNBUFFERED=1
# XLA's persistent compilation cache, kept on the machine between commands: a program of the
# same structure compiles once (the 8 ablation cells of each EDP-TD3 run of one env are one
# program with other checkpoints, 39-44 s of compile per run on the H100; a TD3+BC + EAS cell
# 18-20 s: the summaries' cost.compile_s; `batch.evaluate_runs` lowers each program as a fresh
# process would, so the second of a kind hits). Its saving: benchmarks/compile_cache.py.
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$HOME/.cache/mjx_edp/jax_cache}
DEFERRED_ARG=$([ "${DEFERRED:-1}" = 1 ] && echo --deferred-eval)
nvidia-smi -L || true
log() { grep --line-buffered -v warp | tee -a "$OUT/results.log"; }
T0=$(date +%s)
# the datasets the plan needs (the runner's dry run names them)
# ONLY may be several selections separated by "+": one runner process each, all at once on the
# one GPU (see PARALLEL RUNNERS below).
SELECTIONS=() CUR=""
for a in "${ONLY[@]}"; do
  if [ "$a" = + ]; then SELECTIONS+=("$CUR"); CUR=""; else CUR="$CUR $a"; fi
done
SELECTIONS+=("$CUR")
if [ ${#SELECTIONS[@]} -gt 1 ]; then
  for sel in "${SELECTIONS[@]}"; do
    [ -z "${sel// /}" ] && { echo "an empty selection between '+'s would run the whole table" >&2; exit 2; }
  done
fi
# the default EVAL_RESERVE (header): more runners on the GPU, slower evaluations
if [ "${DEFERRED:-1}" != 1 ]; then DEFAULT_RESERVE=0
elif [ ${#SELECTIONS[@]} -eq 1 ]; then DEFAULT_RESERVE=120
elif [ ${#SELECTIONS[@]} -eq 2 ]; then DEFAULT_RESERVE=260
else DEFAULT_RESERVE=320; fi
EVAL_RESERVE=${EVAL_RESERVE:-$DEFAULT_RESERVE}
# one line per selection: the datasets its cells need
SEL_DATASETS=$(python3 -c '
import sys
from mjx_edp.experiments.tables import PlanError, select
sels = [[]]
for a in sys.argv[2:]:
    sels.append([]) if a == "+" else sels[-1].append(a)
try:
    for sel in sels:
        print(" ".join(sorted({c.dataset for c in select(sys.argv[1], sel)})))
except PlanError as e:
    sys.exit(f"run_cells.sh: {e}")
' "$TABLE" "${ONLY[@]}") || exit 2
DATASETS=$(echo $SEL_DATASETS | tr ' ' '\n' | sort -u | xargs)
echo "datasets: $DATASETS" | log
# ALSO_GENERATE (env): datasets a later command will need, generated in the background on the
# CPU cores from the start of this command, niced below the foreground's own datasets and
# training (the machine keeps ~/.cache/mjx_edp for its next command; ant-maze's
# 1M-transition datasets cost ~5x locomotion's in C physics). One already cached or in this
# command's own list is skipped. Waited for until the budget, then stopped: the writer renames
# only a finished file into place, so a cut one is simply absent.
cached() { python3 -c 'import sys; from mjx_edp.data import registry; registry.locate(sys.argv[1])' "$1" 2>/dev/null; }
all_cached() { local d; for d in "$@"; do cached "$d" || return 1; done; }
BACKGROUND=() STARTED=()
for d in ${ALSO_GENERATE:-}; do
  case " $DATASETS " in *" $d "*) continue ;; esac
  cached "$d" && { echo "$d: already generated" | log; continue; }
  (nice -n 10 env JAX_PLATFORMS=cpu python3 -m mjx_edp.data generate "$d" --backend c 2>&1 \
    | tail -n 2 | log; echo "$d: background generation ended after $(($(date +%s) - T0)) s" | log) &
  BACKGROUND+=($!) STARTED+=("$d")
done
generate() {  # generate DATASET... in parallel (a warm machine keeps its cache from the last call)
  local pids=()
  for d in "$@"; do
    if ! cached "$d"; then
      (JAX_PLATFORMS=cpu python3 -m mjx_edp.data generate "$d" --backend c 2>&1 \
        | tail -n 2 | log; echo "$d: generated after $(($(date +%s) - T0)) s" | log) &
      pids+=($!)
    fi
  done
  # these only, not the background ones
  [ ${#pids[@]} -eq 0 ] || wait "${pids[@]}"
}
# medium-expert is medium then expert: generate both halves in parallel with the rest, then
# medium-expert reuses them from the cache (`generate._cached_part`)
FIRST=() SECOND=()
for d in $DATASETS; do
  case $d in
    *-medium-expert) FIRST+=("${d%-medium-expert}-medium" "${d%-medium-expert}-expert"); SECOND+=("$d") ;;
    *) FIRST+=("$d") ;;
  esac
done
check_samples() {  # check_samples DATASET...: is each docs/datasets.md's sample (`report.sample_id`)?
  JAX_PLATFORMS=cpu python3 - "$@" <<'EOF' 2>&1 | log
import sys
from mjx_edp.data.__main__ import info
from mjx_edp.experiments.report import documented_datasets, sample_id
doc = documented_datasets("docs/datasets.md")
for name in sys.argv[1:]:
    s, d = info(name), doc.get(name)
    same = d is not None and sample_id(s) == sample_id(d)
    isa = s.get("metadata", {}).get("generator/policy_isa") or "?"
    print(f"{name}: {s['transitions']} transitions, {s['episodes']} episodes, normalized "
          f"{s['normalized_score']:.1f} (policy ISA {isa}); docs/datasets.md: {d}; "
          + ("the same sample" if same else "ANOTHER SAMPLE than docs/datasets.md"))
EOF
}
# The foreground datasets generate in one background job; each runner starts as soon as its own
# selection's datasets are there (a selection whose datasets are cached, or quick to make, trains
# while another's are still generating), with what is left of the budget then.
(
  generate $(printf '%s\n' "${FIRST[@]}" | sort -u)
  [ ${#SECOND[@]} -gt 0 ] && generate "${SECOND[@]}"
  check_samples $DATASETS
  echo "datasets ready after $(($(date +%s) - T0)) s" | log
) &
GENERATOR=$!
# Pack the finished summaries every 20 s too, so a command killed at its limit still brings
# back every cell finished before (tar to a temporary name, then an atomic rename).
pack() {
  mkdir -p "${METRICS:-results/metrics}"
  tar -czf "$OUT/.metrics.tar.gz" "${METRICS:-results/metrics}" && mv "$OUT/.metrics.tar.gz" "$OUT/metrics.tar.gz"
}
(while sleep 20; do pack; done) &
PACKER=$!
# Run directories live outside the repository (RUNS_ROOT), so that a later command on the same
# machine finds the checkpoints (an ablation row after its training row).
# PARALLEL RUNNERS: with several selections their runners share the GPU. A program's compile
# (60-90 s on the host's cores, the GPU idle: 76 of EDP-CRR's 234 s on the H200) then overlaps
# the other programs' training and evaluation, which the GPU time-slices. Memory is allocated as
# needed (no preallocation) so that the processes fit side by side. Each projects its own pace
# (--stop-early) as it goes, the others included.
run_selection() {  # run_selection K DATASETS [WORD...]: one runner process, its lines tagged [K]
  local k=$1 datasets=$2
  shift 2
  local only=()
  [ $# -gt 0 ] && only=(--only "$@")
  # wait for this selection's datasets (or for the generator to give up: the runner then reports
  # the missing dataset as its cells' failure)
  until all_cached $datasets || ! kill -0 "$GENERATOR" 2>/dev/null; do sleep 5; done
  local left=$((BUDGET - ($(date +%s) - T0)))
  [ "$left" -lt 0 ] && left=0  # the runner then starts nothing and says so
  echo "runner${k:+ $k} starts after $(($(date +%s) - T0)) s" \
    "(budget ${left} s, ${EVAL_RESERVE} s of it kept for the evaluation)" | log
  python3 -m mjx_edp.experiments run "$TABLE" --steps "$STEPS" "${only[@]}" \
    --root "${RUNS_ROOT:-$HOME/.cache/mjx_edp/runs}" \
    --time-budget "$left" --stop-early --eval-reserve "$EVAL_RESERVE" --no-progress \
    $DEFERRED_ARG ${EXTRA:-} 2>&1 \
    | if [ ${#SELECTIONS[@]} -gt 1 ]; then sed -u "s/^/[$k] /"; else cat; fi | log
  echo "runner${k:+ $k} exit ${PIPESTATUS[0]} after $(($(date +%s) - T0)) s" | log
}
[ ${#SELECTIONS[@]} -gt 1 ] && export XLA_PYTHON_CLIENT_PREALLOCATE=false
RUNNERS=()
mapfile -t SEL_LINES <<<"$SEL_DATASETS"
for k in "${!SELECTIONS[@]}"; do
  # shellcheck disable=SC2086  # a selection is words
  run_selection "$([ ${#SELECTIONS[@]} -gt 1 ] && echo $((k + 1)))" "${SEL_LINES[$k]}" ${SELECTIONS[$k]} &
  RUNNERS+=($!)
done
wait "${RUNNERS[@]}"
wait "$GENERATOR" 2>/dev/null
if [ ${#BACKGROUND[@]} -gt 0 ]; then
  alive() { for p in "${BACKGROUND[@]}"; do kill -0 "$p" 2>/dev/null && return 0; done; return 1; }
  while [ $(($(date +%s) - T0)) -lt "$BUDGET" ] && alive; do
    sleep 5
  done
  kill "${BACKGROUND[@]}" 2>/dev/null
  pkill -f "mjx_edp.data generate" 2>/dev/null
  check_samples $(for d in "${STARTED[@]}"; do cached "$d" && echo "$d"; done)
  echo "background generation ended after $(($(date +%s) - T0)) s" | log
fi
kill $PACKER 2>/dev/null
wait $PACKER 2>/dev/null
pack
ls -la "$OUT"
