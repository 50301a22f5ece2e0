#!/usr/bin/env bash
# Train the ant-maze controller on one GPU in resumable segments of a wall-clock budget each.
#   OUT=/some/dir [STATE=resume.tar.gz] bash scripts/gpu/train_antmaze_controller.sh [SECONDS]
# PPO needs many more steps than one segment gives (one H100 shared with halfcheetah's SAC made
# 5.2M steps in 449 s, compile included, 2026-12-15), so each call trains `SECONDS` (default 420)
# more, starting from STATE when it exists (`train_antmaze --resume`), and writes to $OUT:
#   antmaze-ppo.tar.gz  the new resume state (segments.json + the last PPO checkpoint, ~1 MB):
#                       pass it as STATE to the next call
#   policies.tar.gz     antmaze-controller.{npz,json}: unpack into mjx_edp/data/generate/policies
#                       once the CPU check passes (`python -m mjx_edp.data.generate.antmaze_success
#                       MAZE --backend c --record` for umaze, medium, large: >= 80% each)
#   antmaze.log
# EXTRA (env) adds train_antmaze options (the last of a repeated option wins: a CPU smoke test
# shrinks the run with it).
set -u
OUT=${OUT:-/tmp/antmaze_out}
BUDGET=${1:-420}
STATE=${STATE:-}
WORK=$(mktemp -d)
CKPT=$WORK/ckpt
POL=$WORK/pol
mkdir -p "$OUT" "$CKPT" "$POL"
RESUME=()
if [ -n "$STATE" ] && [ -f "$STATE" ]; then
  tar -xzf "$STATE" -C "$CKPT" && RESUME=(--resume)
fi
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_MEM_FRACTION=0.5
nvidia-smi -L || true
# the hard limit leaves time to pack the state even if one PPO epoch overruns the budget; a
# killed segment still resumes from its last checkpoint (segments.json is kept current)
timeout $((BUDGET + 120)) python3 -m mjx_edp.data.generate.train_antmaze --steps 1000000000 --evals 400 \
  --time-budget "$BUDGET" --success-mazes --checkpoint-dir "$CKPT" "${RESUME[@]}" --out "$POL" ${EXTRA:-} 2>&1 \
  | grep --line-buffered -v warp | tee "$OUT/antmaze.log"
# keep only what --resume reads: segments.json and the last segment's last checkpoint
python3 - "$CKPT" <<'PY'
import shutil, sys
from pathlib import Path
from mjx_edp.data.generate.train_antmaze import latest_checkpoint
ckpt = Path(sys.argv[1])
keep = latest_checkpoint(ckpt)
for seg in ckpt.glob("segment-*"):
    for step in seg.iterdir():
        if step != keep:
            shutil.rmtree(step)
PY
tar -czf "$OUT/antmaze-ppo.tar.gz" -C "$CKPT" .
tar -czf "$OUT/policies.tar.gz" -C "$POL" .
ls -la "$OUT"
