"""Detached runs and their collection: `run ... --detach` and `collect`.

A long table run started with `--detach` goes on in its own process session, so it outlives the
shell (an ssh logout, a job step that must return) and writes its output to a log; `collect`
later says which runs are still going, shows the end of each log and packs what finished: the
summaries, the logs and, on request, each finished cell's last checkpoint (`--checkpoints`, the
full state: training can go on from it) or evaluation copies of the checkpoints RAT averages
(`--eval-checkpoints`: `run.checkpoint.write_evaluation_copy`, a quarter of the size, enough for the
evaluation tables, samplers and ablations, on another machine).

    python -m mjx_edp.experiments run locomotion --steps 1000000 --deferred-eval --detach
    python -m mjx_edp.experiments collect --out collected/ --checkpoints
    tar xzf collected/locomotion__hopper-medium__edp_td3.eval.tar.gz -C runs/   # elsewhere

Each detached run is a job under `<root>/jobs/`: `<id>.json` (its command, process id and start
time), `<id>.log` (its output) and, once it has ended, `<id>.exit` (its exit status: 0 done, 1
some cells not run, 3 stopped by the time budget; see the CLI's doc).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import time
from pathlib import Path

JOBS = "jobs"
RUNNING = 4  # `collect`'s exit status while a job is still running


def jobs_dir(root: str | Path) -> Path:
    return Path(root) / JOBS


def start(argv: list[str], root: str | Path) -> dict:
    """Start `python -m mjx_edp.experiments *argv` in a new process session; its job record."""
    d = jobs_dir(root)
    d.mkdir(parents=True, exist_ok=True)
    job = time.strftime("%Y%m%d-%H%M%S", time.gmtime()) + f"-{os.getpid()}"
    log, exit_file = d / f"{job}.log", d / f"{job}.exit"
    cmd = [sys.executable, "-m", "mjx_edp.experiments", *argv]
    with open(log, "ab") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "mjx_edp.experiments.detach", str(exit_file), *cmd],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    record = {
        "job": job,
        "pid": proc.pid,
        "argv": cmd,
        "cwd": os.getcwd(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "log": str(log),
    }
    (d / f"{job}.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def jobs(root: str | Path) -> list[dict]:
    """Every job under `root`, oldest first, with "state": running | exited | lost (its process
    is gone without an exit status: killed, or the machine restarted) and "exit"."""
    out = []
    for f in sorted(jobs_dir(root).glob("*.json")):
        rec = json.loads(f.read_text())
        exit_file = f.with_suffix(".exit")
        if exit_file.is_file():
            rec["state"], rec["exit"] = "exited", int(exit_file.read_text().strip() or -1)
        elif _alive(int(rec["pid"])):
            rec["state"], rec["exit"] = "running", None
        else:
            rec["state"], rec["exit"] = "lost", None
        out.append(rec)
    return out


def tail(path: str | Path, lines: int) -> list[str]:
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        return []
    # progress bars rewrite one line with carriage returns: keep the last state of each
    return [ln.rsplit("\r", 1)[-1] for ln in text.splitlines()[-lines:]]


def pack_metrics(metrics: str | Path, out: Path) -> Path | None:
    """`out/metrics.tar.gz`: the summaries under `metrics` (paths relative to its parent), written
    to a temporary name and renamed, so a reader never sees a cut archive."""
    metrics = Path(metrics)
    if not metrics.is_dir():
        return None
    path = out / "metrics.tar.gz"
    tmp = out / ".metrics.tar.gz"
    with tarfile.open(tmp, "w:gz") as tar:
        tar.add(metrics, arcname=metrics.name)
    tmp.replace(path)
    return path


def _keep_under(tmp: Path, path: Path, max_mb: float | None) -> float | None:
    """Rename the written archive `tmp` to `path` and return its size in MB, or delete it and
    return None when it is over `max_mb`."""
    mb = tmp.stat().st_size / 2**20
    if max_mb is not None and mb > max_mb:
        tmp.unlink()
        return None
    tmp.replace(path)
    return mb


def pack_checkpoints(metrics: str | Path, out: Path, max_mb: float | None) -> list[str]:
    """For each summarised training cell whose run directory is here: its last checkpoint with
    the run's config, as `out/<table>__<cell>.ckpt.tar.gz` (loadable by `mjx_edp.eval` once
    unpacked); one over `max_mb` is left out and said so. Lines to print."""
    from mjx_edp.run import checkpoint as ck

    lines = []
    for f, run_dir in _summarised_runs(metrics):
        step = ck.latest_step(run_dir)
        if step is None:
            continue
        name = f"{f.parent.name}__{f.stem}.ckpt.tar.gz"
        path, tmp = out / name, out / f".{name}"
        with tarfile.open(tmp, "w:gz") as tar:
            for p in sorted(run_dir.iterdir()):
                if p.is_file():
                    tar.add(p, arcname=f"{run_dir.name}/{p.name}")
            step_dir = ck.checkpoint_dir(run_dir) / str(step)
            tar.add(step_dir, arcname=f"{run_dir.name}/{step_dir.relative_to(run_dir)}")
        mb = _keep_under(tmp, path, max_mb)
        lines.append(
            f"wrote {path} (step {step}, {mb:.1f} MB)"
            if mb is not None
            else f"{name}: over --max-checkpoint-mb {max_mb:g}; left out"
        )
    return lines


def _summarised_runs(metrics: str | Path):
    """(summary file, run dir) of each summarised training cell whose run directory is here."""
    from mjx_edp.run import checkpoint as ck

    for f in sorted(Path(metrics).glob("*/*.json")):
        summary = json.loads(f.read_text())
        run_dir = Path(summary.get("run_dir") or "")
        if summary.get("kind") == "train" and ck.checkpoint_dir(run_dir).is_dir():
            yield f, run_dir


def pack_eval_checkpoints(metrics: str | Path, out: Path, max_mb: float | None) -> list[str]:
    """For each summarised training cell whose run directory is here: evaluation copies of the
    checkpoints RAT averages (`runner.rat_steps`), as `out/<table>__<cell>.eval.tar.gz`, which
    unpacks to the run directory's name (put it under the runner's --root to run the cell's
    evaluation cells there); one over `max_mb` is left out and said so. Lines to print."""
    import tempfile

    from mjx_edp.experiments.runner import rat_steps
    from mjx_edp.run import checkpoint as ck

    lines = []
    for f, run_dir in _summarised_runs(metrics):
        cfg = ck.read_run_config(run_dir)
        have = ck.saved_steps(run_dir)
        steps = [s for s in rat_steps(cfg) if s in have]
        name = f"{f.parent.name}__{f.stem}.eval.tar.gz"
        if not steps:
            lines.append(f"{name}: none of the checkpoints RAT averages is in {run_dir}; left out")
            continue
        path, tmp = out / name, out / f".{name}"
        with tempfile.TemporaryDirectory(dir=out) as stage:
            copy = ck.write_evaluation_copy(run_dir, steps, stage)
            with tarfile.open(tmp, "w:gz") as tar:
                tar.add(copy, arcname=copy.name)
        mb = _keep_under(tmp, path, max_mb)
        if mb is None:
            lines.append(f"{name}: over --max-checkpoint-mb {max_mb:g}; left out")
            continue
        gone = len(rat_steps(cfg)) - len(steps)
        full = sum(
            p.stat().st_size
            for s in steps
            for p in (ck.checkpoint_dir(run_dir) / str(s)).rglob("*")
            if p.is_file()
        )
        lines.append(
            f"wrote {path} (steps {steps[0]}-{steps[-1]}, {len(steps)} checkpoint"
            + ("s" if len(steps) > 1 else "")
            + (f", {gone} of RAT's not in the run" if gone else "")
            + f", {mb:.1f} MB; the run's own {full / 2**20:.1f} MB on disk)"
        )
    return lines


def collect(
    root: str | Path,
    metrics: str | Path,
    out: str | Path | None = None,
    lines: int = 15,
    wait: float = 0.0,
    checkpoints: bool = False,
    max_mb: float | None = None,
    eval_checkpoints: bool = False,
    echo=print,
) -> int:
    """Report every job under `root` (waiting up to `wait` seconds for running ones), and pack
    the summaries, the logs, (`checkpoints`) the last checkpoints and (`eval_checkpoints`)
    evaluation copies of RAT's checkpoints into `out`. Exit status:
    0 none running, RUNNING while some still run (collect again later)."""
    deadline = time.monotonic() + wait
    found = jobs(root)
    while any(j["state"] == "running" for j in found) and time.monotonic() < deadline:
        time.sleep(min(10.0, max(0.0, deadline - time.monotonic())))
        found = jobs(root)
    if not found:
        echo(f"no detached runs under {jobs_dir(root)}")
    for j in found:
        status = j["state"] + (f" (exit {j['exit']})" if j["exit"] is not None else "")
        echo(f"job {j['job']}: {status}, started {j['started']}: {' '.join(j['argv'][3:])}")
        for ln in tail(j["log"], lines):
            echo(f"  | {ln}")
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        packed = pack_metrics(metrics, out)
        echo(f"wrote {packed}" if packed else f"no summaries under {metrics} yet")
        for j in found:
            log = Path(j["log"])
            if log.is_file():
                (out / log.name).write_bytes(log.read_bytes())
        if checkpoints:
            for ln in pack_checkpoints(metrics, out, max_mb):
                echo(ln)
        if eval_checkpoints:
            for ln in pack_eval_checkpoints(metrics, out, max_mb):
                echo(ln)
    return RUNNING if any(j["state"] == "running" for j in found) else 0


def _wrapper(argv: list[str]) -> int:
    """`python -m mjx_edp.experiments.detach EXIT_FILE CMD...`: run CMD, then record its exit."""
    exit_file, cmd = argv[0], argv[1:]
    rc = subprocess.call(cmd)
    Path(exit_file).write_text(f"{rc}\n")
    return rc


if __name__ == "__main__":
    sys.exit(_wrapper(sys.argv[1:]))
