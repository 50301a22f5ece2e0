"""The small committed record of one finished cell: `results/metrics/<table>/<dataset>__<algo>.json`.

It holds what the report needs and nothing a run directory is needed for: the run's length and
evaluation protocol, per-seed evaluation curves (training cells) or per-checkpoint per-seed scores
(evaluation cells), RAT and OMS per seed (`mjx_edp.eval.metrics`), the sampler settings, the
behaviour data's own score, and the cost (it/s, wall and compile time, device, device-hours) with
the git revisions (`git`: the code that wrote the summary, and evaluated an evaluation cell;
`cost.session_git`, `cost.session_data_digest`: the code and data of each training session).
Run directories (checkpoints) stay out of git; these files go in.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mjx_edp.eval import metrics as em
from mjx_edp.experiments.tables import Cell
from mjx_edp.run import checkpoint as ck
from mjx_edp.run import runinfo
from mjx_edp.run.sinks import read_metrics

SCHEMA = 1


def summary_path(metrics_root: str | Path, cell: Cell) -> Path:
    return Path(metrics_root) / cell.table / f"{cell.key}.json"


def read_summary(path: str | Path) -> dict | None:
    path = Path(path)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:  # a file cut by a kill: treat the cell as not done
        return None


class SummaryExists(ValueError):
    """Another command wrote this cell's summary meanwhile (two machines on one cell)."""


def write_summary(path: str | Path, summary: dict) -> Path:
    """Write a cell's summary; one already there at the same or a longer length (written by
    another command since this one planned) is never replaced: SummaryExists, and the run
    directory, untouched, can be summarised again once the two are compared."""
    path = Path(path)
    old = read_summary(path)
    if old is not None and old.get("steps", 0) >= summary.get("steps", 0):
        raise SummaryExists(
            f"{path} appeared while this cell ran ({old.get('steps')} steps, run dir "
            f"{old.get('run_dir') or old.get('source', {}).get('run_dir')}): not replaced; compare "
            f"it with {summary.get('run_dir') or summary.get('source', {}).get('run_dir')} and "
            "move one away, then run again to summarise"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
    tmp.replace(path)
    return path


def seed_stats(per_seed) -> dict[str, Any]:
    v = np.asarray(per_seed, np.float64)
    return {"per_seed": [float(x) for x in v], "mean": float(v.mean()), "std": float(v.std())}


def _latest_meta(run_dir: Path) -> tuple[dict, int] | None:
    if not ck.checkpoint_dir(run_dir).is_dir():
        return None
    mngr = ck.Checkpointer(run_dir, read_only=True)
    try:
        step = mngr.latest_step()
        return None if step is None else (mngr.read_meta(step), int(step))
    finally:
        mngr.close()


class RecordedEvals(NamedTuple):
    """What a run's latest checkpoint says about its evaluations (metrics.jsonl holds only seed
    means): the steps, per-evaluation per-seed scores, ant-maze's per-seed flip fractions of the
    evaluations that measured them (`record.RunRecord.flipped`), and the checkpoint's step."""

    steps: list[int]
    history: list[list[float]]
    flipped: dict[int, list[float]]
    checkpoint_step: int | None


def recorded_evals(run_dir: Path) -> RecordedEvals:
    """One read of the latest checkpoint's metadata (a run without one: nothing recorded)."""
    found = _latest_meta(run_dir)
    if found is None:
        return RecordedEvals([], [], {}, None)
    meta, step = found
    flipped = {int(x): [float(v) for v in per_seed] for x, per_seed in meta.get("eval_flipped", [])}
    return RecordedEvals([int(x) for x in meta["eval_steps"]], meta["eval_history"], flipped, step)


def flipped_field(flipped: dict[int, list[float]]) -> dict[str, Any] | None:
    """The summary's `eval_flipped`: the steps that measured it and their per-seed fractions."""
    if not flipped:
        return None
    steps = sorted(flipped)
    return {"steps": steps, "per_seed": [flipped[x] for x in steps]}


def train_cost(run_dir: Path, deferred: dict | None = None) -> dict[str, Any]:
    """Throughput and time of every session of a run (`run_info.json`, `metrics.jsonl`). A session
    whose program several cells shared counts its time once per cell in `wall_s`/`compile_s`,
    and divided among the cells in `*_share_s` and `device_hours`, so that sums over cells are
    the device's time. `deferred`: a batched evaluation after training, counted the same way."""
    info = json.loads((run_dir / "run_info.json").read_text())
    sessions = info.get("sessions", [])
    rows = read_metrics(run_dir)
    seconds = session_seconds(sessions, rows)
    run_s = sum(seconds)
    compile_s = sum(sum(s.get("compile_s", {}).values()) for s in sessions)
    # run directories that shared each session's program ("cells_in_program" in older runs)
    cells = [
        max(1, int(s.get("members_in_program") or s.get("cells_in_program") or 1)) for s in sessions
    ]
    run_share = sum(t / n for t, n in zip(seconds, cells, strict=True))
    compile_share = sum(
        sum(s.get("compile_s", {}).values()) / n for s, n in zip(sessions, cells, strict=True)
    )
    its = [r["train/iterations_per_s"] for r in rows if r.get("train/iterations_per_s")]
    eval_s = sum(r.get("eval/seconds") or 0.0 for r in rows)
    device = info.get("device", {})
    shared = [s["runs_in_program"] for s in sessions if s.get("runs_in_program")]
    extra = {}
    if deferred is not None:
        t, share = deferred["timing"], deferred["share"]
        run_s += t["run_s"]
        compile_s += t["compile_s"]
        eval_s += t["run_s"]
        run_share += t["run_s"] * share
        compile_share += t["compile_s"] * share
        extra["deferred_eval"] = {
            "steps": [int(x) for x in deferred["evaluated_steps"]],
            "compile_s": round(t["compile_s"], 3),
            "run_s": round(t["run_s"], 3),
            "load_s": round(t.get("load_s", 0.0), 3),
            "programs": t.get("programs", 1),
            "precompiled": t.get("precompiled", 0),  # of those, compiled during the training
            "share": round(share, 4),
        }
    return {
        "train_iterations_per_s": float(np.median(its)) if its else None,
        "wall_s": round(run_s, 3),  # training + evaluations, without compiling
        "eval_s": round(eval_s, 3),
        "compile_s": round(compile_s, 3),
        "wall_share_s": round(run_share, 3),
        "compile_share_s": round(compile_share, 3),
        "sessions": len(sessions),
        # the code each session trained with (None: a session of before 2026-12-15)
        "session_git": [s.get("git") for s in sessions],
        # the data each session trained on (`setup.data_digest`; None: a session older than
        # the digest), so a reader can tell that a resumed run saw one sample throughout
        "session_data_digest": [s.get("data_digest") for s in sessions],
        # sessions killed before they recorded any time: theirs is estimated from metrics.jsonl
        "sessions_estimated": sum("run_s" not in s for s in sessions),
        **_device_cost(device, run_share + compile_share),
        # How many runs (cells x seeds) shared the program and its devices, and with whom.
        "runs_in_program": max(shared) if shared else None,
        "shared_with": sorted({o for s in sessions for o in s.get("shared_with", [])}),
        "parallel": sessions[-1].get("parallel") if sessions else None,
        **extra,
    }


def session_seconds(sessions: list[dict], rows: list[dict]) -> list[float]:
    """Run time of each session (training + evaluations, no compiling): as recorded; for a
    session killed before it recorded any (runs of before 2026-12-15 kept none until the end),
    the time of the metrics rows it wrote before the next session resumed: every chunk's steps
    over its iterations/s, plus its evaluations' seconds. A killed session's work after its
    last checkpoint was redone by the next, and counts in neither."""
    rows = sorted(rows, key=lambda r: r["step"])
    out = []
    for i, s in enumerate(sessions):
        if "run_s" in s:
            out.append(float(s["run_s"]))
            continue
        lo = int(s.get("from_step", 0))
        hi = int(sessions[i + 1].get("from_step", lo)) if i + 1 < len(sessions) else None
        t, prev = 0.0, lo
        for r in rows:
            step = int(r["step"])
            if step <= lo or (hi is not None and step > hi):
                continue
            if r.get("train/iterations_per_s"):
                t += (step - prev) / r["train/iterations_per_s"]
            t += r.get("eval/seconds") or 0.0
            prev = step
        out.append(t)
    return out


def _device_cost(device: dict, seconds: float) -> dict[str, Any]:
    count = int(device.get("count") or 1)
    return {
        "device_kind": device.get("device_kind"),
        "backend": device.get("backend"),
        "device_count": count,
        # GPU-hours on accelerators; on CPU the same product, reported as CPU time.
        "device_hours": round(seconds * count / 3600.0, 5),
    }


def dataset_info(name: str) -> dict[str, Any] | None:
    """The behaviour data's size and D4RL normalized score, for context beside the results."""
    from mjx_edp.data.__main__ import info
    from mjx_edp.data.errors import DatasetError

    try:
        s = info(name)
    except (DatasetError, OSError, KeyError, ValueError):
        return None
    keys = ("transitions", "episodes", "normalized_score", "mean_episode_return", "source")
    out = {k: s.get(k) for k in keys}
    if "success_rate" in s:
        out["success_rate"] = s["success_rate"]
    isa = (s.get("metadata") or {}).get("generator/policy_isa")
    if isa:  # the CPU arithmetic that made this sample (`generate.cpu_isa`)
        out["policy_isa"] = isa
    return out


def _common(cell: Cell, cfg_dict: dict, sampling: dict | None) -> dict[str, Any]:
    return {
        "schema": SCHEMA,
        "table": cell.table,
        "dataset": cell.dataset,
        "algo": cell.algo,
        "kind": cell.kind,
        "family": cell.family,
        "steps": int(cfg_dict["train"]["steps"]),
        "seeds": int(cfg_dict["num_seeds"]),
        "eval_every": int(cfg_dict["eval"]["every"]),
        "sampling": sampling,
        "git": runinfo.git_revision(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def train_summary(
    cell: Cell,
    cfg,
    run_dir: Path,
    sampling: dict | None,
    data: dict | None,
    deferred: dict | None = None,
) -> dict[str, Any]:
    """Summary of a finished training run (`cfg`: its resolved RunConfig). `deferred`: the
    runner's batched evaluation of its checkpoints (`runner._deferred_evaluation`), which gives
    the history and adds its share of that program's time to the cost."""
    if deferred is None:
        steps, history, flipped, _ = recorded_evals(run_dir)
        cost = train_cost(run_dir)
    else:
        steps, history = deferred["steps"], deferred["history"]
        flipped = deferred.get("flipped", {})
        cost = train_cost(run_dir, deferred)
    h = np.asarray(history, np.float64).reshape(len(steps), -1)
    cfg_dict = cfg.to_dict()
    extra = {}
    if deferred is not None:
        # the episodes of the RAT window's evaluations, where they differ from `episodes`
        final = {n for x, n in deferred.get("episodes", {}).items() if x in steps[-em.RAT_WINDOW :]}
        if final and final != {int(cfg.eval.episodes)}:
            extra["final_episodes"] = int(max(final))
        one = deferred.get("one_sample")
        if one is not None:
            o = np.asarray(one["history"], np.float64).reshape(len(one["steps"]), -1)
            extra["one_sample"] = {
                "sampling_overrides": {"num_candidates": 1},
                "eval_steps": one["steps"],
                "eval_per_seed": o.tolist(),
                "rat": seed_stats(em.rat(o)),
                "oms": seed_stats(em.oms(o)),
            }
    return {
        **_common(cell, cfg_dict, sampling),
        **extra,
        "episodes": int(cfg.eval.episodes),
        "eval_steps": steps,
        "eval_per_seed": h.tolist(),  # (evaluations, seeds)
        "eval_flipped": flipped_field(flipped),  # ant-maze
        "rat": seed_stats(em.rat(h)),
        "oms": seed_stats(em.oms(h)),
        "rat_window": em.RAT_WINDOW,
        "dataset_info": data,
        "cost": cost,
        "run_dir": str(run_dir),
        "config": cfg_dict,
        "agent": _recorded_agent(run_dir),
    }


def _recorded_agent(run_dir: Path) -> dict | None:
    """The agent's resolved hyper-parameters the run recorded (`setup.agent_record`), if any."""
    try:
        return json.loads((Path(run_dir) / ck.CONFIG_FILE).read_text()).get("agent")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None


def eval_summary(
    cell: Cell,
    cfg,
    source_dir: Path,
    steps: list[int],
    scores: np.ndarray,
    sampling: dict | None,
    timing: dict,
    episodes: int,
    shared_with: list[str] = (),
    program: dict | None = None,
) -> dict[str, Any]:
    """Summary of an evaluation cell: `scores` (checkpoints, seeds, episodes) of the source run's
    last checkpoints; RAT = the mean over those checkpoints (the training run's RAT window).
    `shared_with`: the cells evaluated in the same call (its cost is split evenly); `program`:
    the compile and run seconds of the cell's own compiled program in that call
    (`batch.evaluate_runs`'s `by_run`), what one sampler costs."""
    per_seed = np.asarray(scores, np.float64).mean(-1)  # (checkpoints, seeds)
    share = 1.0 / (1 + len(shared_with))
    own = {} if program is None else {"program": {k: round(v, 3) for k, v in program.items()}}
    return {
        **_common(cell, cfg.to_dict(), sampling),
        "episodes": int(episodes),
        "source": {
            "table": cell.source.table,
            "algo": cell.source_algo,
            "run_dir": str(source_dir),
        },
        "sampling_overrides": dict(cell.sampling),
        "checkpoint_steps": [int(s) for s in steps],
        "scores_per_seed": per_seed.tolist(),
        "rat": seed_stats(em.rat(per_seed)),
        "final": seed_stats(per_seed[-1]),
        "cost": {
            "compile_s": round(timing["compile_s"], 3),
            "wall_s": round(timing["run_s"], 3),
            "env_steps": timing["env_steps"],
            "wall_share_s": round(timing["run_s"] * share, 3),
            "compile_share_s": round(timing["compile_s"] * share, 3),
            "programs": timing.get("programs", 1),
            "shared_with": sorted(shared_with),
            **own,
            **_device_cost(runinfo.device(), (timing["compile_s"] + timing["run_s"]) * share),
        },
        "config": cfg.to_dict(),  # the source run's
    }
