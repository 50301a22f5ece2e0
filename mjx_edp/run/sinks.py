"""One metrics interface: `MetricSink.write(step, {namespaced: value})` goes to
`metrics.jsonl` (always) and TensorBoard. On resume both are rewound to the checkpoint's step:
JSONL lines after it are dropped, and TensorBoard purges the events after it."""

from __future__ import annotations

import json
import math
from pathlib import Path

METRICS_FILE = "metrics.jsonl"


def _plain(v):
    v = float(v) if not isinstance(v, (int, str, bool)) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


def read_metrics(run_dir: str | Path) -> list[dict]:
    f = Path(run_dir) / METRICS_FILE
    if not f.exists():
        return []
    rows = []
    for line in f.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill
            continue
    return rows


def rewind_jsonl(run_dir: Path, step: int) -> None:
    rows = [r for r in read_metrics(run_dir) if r.get("step", 0) <= step]
    tmp = run_dir / (METRICS_FILE + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in rows))
    tmp.replace(run_dir / METRICS_FILE)


class MetricSink:
    def __init__(self, run_dir: Path, resume_step: int | None = None, tensorboard: bool = True):
        self.run_dir = Path(run_dir)
        rewind_jsonl(self.run_dir, resume_step or 0)
        self._jsonl = open(self.run_dir / METRICS_FILE, "a")  # noqa: SIM115
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            purge = None if resume_step is None else resume_step + 1
            self._tb = SummaryWriter(str(self.run_dir / "tensorboard"), purge_step=purge)

    def write(self, step: int, metrics: dict) -> None:
        row = {"step": int(step), **{k: _plain(v) for k, v in metrics.items()}}
        self._jsonl.write(json.dumps(row) + "\n")
        self._jsonl.flush()
        if self._tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)) and not isinstance(v, bool):
                    self._tb.add_scalar(k, v, int(step))

    def close(self) -> None:
        self._jsonl.close()
        if self._tb is not None:
            self._tb.close()
