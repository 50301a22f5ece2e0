#!/usr/bin/env bash
# Run cells of the results tables (issue 6) on one fresh GPU machine inside one 10-minute command.
#   OUT=/some/dir bash scripts/results_gpu.sh TABLE SECONDS STEPS [ONLY...]
# e.g.  OUT=$OUT bash scripts/results_gpu.sh all 470 100000 walker2d-medium walker2d-medium-replay walker2d-medium-expert edp_td3
# 1. generates the datasets the selected cells need with MuJoCo C physics and the behaviour policy
#    on the CPU (`--backend c`, JAX_PLATFORMS=cpu: the machine's CPU cores while the GPU idles,
#    one process per dataset), and logs whether each matches docs/datasets.md's row (generation
#    is deterministic per recipe, seed and floating point; a policy run on the GPU gave another
#    sample in session 10, see docs/RESULTS.md);
# 2. runs `python -m mjx_edp.experiments run TABLE --steps STEPS --time-budget SECONDS` (datasets
#    of one env and algorithm in one program: the runner's default on a GPU);
# 3. writes $OUT/metrics.tar.gz (results/metrics/: every finished cell's summary - untar it in the
#    repository root and commit) and $OUT/results.log. A cell the budget cut is lost with the
#    machine (its checkpoints are too large to bring back): size ONLY to what fits.
# DEFERRED=1 (the default) passes --deferred-eval: the training group only checkpoints, then all
# its checkpoints are evaluated in one batched program (the same scores; on an H200 the loop's
# evaluations were 172 of TD3+BC's 224 s, while one EAS cell's 3000 episodes took 22 s). The
# budget projection sees only the training: leave the batched evaluation's time inside SECONDS.
# Measured on one H100 (session 11, 100k steps x 3 seeds, deferred evaluation, warm cache): a
# TD3+BC row of 3 datasets 1:42 in all (on an H200 with the loop's evaluations: 5:00); an EDP-TD3
# row of 2 datasets 3:17-3:26, EDP-IQL 2:46; one dataset's 8 ablation cells 1:33 (hopper) - 1:59
# (walker2d); a TD3+BC + EAS cell 0:30; generating 3 halfcheetah datasets 66 s, 2 walker2d 84 s.
# ALSO_GENERATE (env, names): datasets for a later command, generated in the background.
# EXTRA (env) adds runner options (a CPU smoke test: EXTRA="--eval-every 100 --episodes 2 --seeds 2
# --set train.chunk=50 --metrics /tmp/m"); METRICS (env) is where the summaries are (results/metrics);
# RUNS_ROOT (env) where the run directories are (~/.cache/mjx_edp/runs).
# STEPS is the one length of every cell of a table (issue 6): keep it what results/metrics holds.
set -u
TABLE=$1
BUDGET=$2
STEPS=$3
shift 3
ONLY=("$@")
OUT=${OUT:-/tmp/results_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
DEFERRED_ARG=$([ "${DEFERRED:-1}" = 1 ] && echo --deferred-eval)
nvidia-smi -L || true
log() { grep --line-buffered -v warp | tee -a "$OUT/results.log"; }
T0=$(date +%s)
# the datasets the plan needs (the runner's dry run names them)
ONLY_ARGS=()
[ ${#ONLY[@]} -gt 0 ] && ONLY_ARGS=(--only "${ONLY[@]}")
DATASETS=$(python3 -c '
import sys
from mjx_edp.experiments.tables import select
print(" ".join(sorted({c.dataset for c in select(sys.argv[1], sys.argv[2:])})))
' "$TABLE" "${ONLY[@]}")
echo "datasets: $DATASETS" | log
generate() {  # generate DATASET... in parallel (a warm machine keeps its cache from the last call)
  for d in "$@"; do
    if ! python3 -c 'import sys; from mjx_edp.data import registry; registry.locate(sys.argv[1])' \
      "$d" 2>/dev/null; then
      (JAX_PLATFORMS=cpu python3 -m mjx_edp.data generate "$d" --backend c 2>&1 \
        | tail -n 2 | log) &
    fi
  done
  wait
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
generate $(printf '%s\n' "${FIRST[@]}" | sort -u)
[ ${#SECOND[@]} -gt 0 ] && generate "${SECOND[@]}"
check_samples() {  # check_samples DATASET...: is each docs/datasets.md's sample?
  JAX_PLATFORMS=cpu python3 - "$@" <<'EOF' 2>&1 | log
import sys
from mjx_edp.data.__main__ import info
from mjx_edp.experiments.report import documented_datasets
doc = documented_datasets("docs/datasets.md")
for name in sys.argv[1:]:
    s, d = info(name), doc.get(name)
    same = d is not None and (s["transitions"], s["episodes"]) == (d["transitions"], d["episodes"])
    print(f"{name}: {s['transitions']} transitions, {s['episodes']} episodes, normalized "
          f"{s['normalized_score']:.1f}; docs/datasets.md: {d}; "
          + ("the same sample" if same else "ANOTHER SAMPLE than docs/datasets.md"))
EOF
}
check_samples $DATASETS
echo "datasets ready after $(($(date +%s) - T0)) s" | log
# ALSO_GENERATE (env): datasets a later command will need, generated in the background on the
# CPU cores while this command trains (a warm machine keeps ~/.cache/mjx_edp for its next
# command; ant-maze's 1M-transition datasets cost ~5x locomotion's in C physics). Waited for
# until the budget, then stopped: the writer renames only a finished file into place.
BACKGROUND=()
for d in ${ALSO_GENERATE:-}; do
  (nice -n 10 env JAX_PLATFORMS=cpu python3 -m mjx_edp.data generate "$d" --backend c 2>&1 \
    | tail -n 2 | log) &
  BACKGROUND+=($!)
done
LEFT=$((BUDGET - ($(date +%s) - T0)))
# Pack the finished summaries every 20 s too, so a command killed at its limit still brings
# back every cell finished before (tar to a temporary name, then an atomic rename).
pack() {
  mkdir -p "${METRICS:-results/metrics}"
  tar -czf "$OUT/.metrics.tar.gz" "${METRICS:-results/metrics}" && mv "$OUT/.metrics.tar.gz" "$OUT/metrics.tar.gz"
}
(while sleep 20; do pack; done) &
PACKER=$!
# Run directories live outside the tree the device tool copies in (a carried folder replaces
# what is there, so runs/ inside it would not outlive the call): the next command on the same
# warm machine finds the checkpoints (an ablation row after its training row, in another call).
python3 -m mjx_edp.experiments run "$TABLE" --steps "$STEPS" "${ONLY_ARGS[@]}" \
  --root "${RUNS_ROOT:-$HOME/.cache/mjx_edp/runs}" \
  --time-budget "$LEFT" --ephemeral --no-progress $DEFERRED_ARG ${EXTRA:-} 2>&1 | log
echo "runner exit ${PIPESTATUS[0]} after $(($(date +%s) - T0)) s" | log
if [ ${#BACKGROUND[@]} -gt 0 ]; then
  alive() { for p in "${BACKGROUND[@]}"; do kill -0 "$p" 2>/dev/null && return 0; done; return 1; }
  while [ $(($(date +%s) - T0)) -lt "$BUDGET" ] && alive; do
    sleep 5
  done
  kill "${BACKGROUND[@]}" 2>/dev/null
  pkill -f "mjx_edp.data generate" 2>/dev/null
  check_samples $(for d in $ALSO_GENERATE; do
    python3 -c 'import sys; from mjx_edp.data import registry; registry.locate(sys.argv[1]); print(sys.argv[1])' \
      "$d" 2>/dev/null; done)
  echo "background generation ended after $(($(date +%s) - T0)) s" | log
fi
kill $PACKER 2>/dev/null
wait $PACKER 2>/dev/null
pack
ls -la "$OUT"
