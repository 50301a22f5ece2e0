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
# budget projection sees only the training: leave the batched evaluation's time (~30 s TD3+BC,
# est. ~200 s for an EDP row of 27,000 EAS episodes, not yet measured) inside SECONDS.
# EXTRA (env) adds runner options (a CPU smoke test: EXTRA="--eval-every 100 --episodes 2 --seeds 2
# --set train.chunk=50 --metrics /tmp/m"); METRICS (env) is where the summaries are (results/metrics).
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
JAX_PLATFORMS=cpu python3 - $DATASETS <<'EOF' 2>&1 | log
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
echo "datasets ready after $(($(date +%s) - T0)) s" | log
LEFT=$((BUDGET - ($(date +%s) - T0)))
# Pack the finished summaries every 20 s too, so a command killed at its limit still brings
# back every cell finished before (tar to a temporary name, then an atomic rename).
pack() {
  mkdir -p "${METRICS:-results/metrics}"
  tar -czf "$OUT/.metrics.tar.gz" "${METRICS:-results/metrics}" && mv "$OUT/.metrics.tar.gz" "$OUT/metrics.tar.gz"
}
(while sleep 20; do pack; done) &
PACKER=$!
python3 -m mjx_edp.experiments run "$TABLE" --steps "$STEPS" "${ONLY_ARGS[@]}" \
  --time-budget "$LEFT" --ephemeral --no-progress $DEFERRED_ARG ${EXTRA:-} 2>&1 | log
echo "runner exit ${PIPESTATUS[0]} after $(($(date +%s) - T0)) s" | log
kill $PACKER 2>/dev/null
wait $PACKER 2>/dev/null
pack
ls -la "$OUT"
