"""What one run leaves in its directory while it trains, whether it has a program to itself or
shares one with other runs (`group.py`): config.json, run_info.json (one session per command),
metrics.jsonl / TensorBoard, the evaluation history with its learning curve, and checkpoints of
its own `TrainState`. So every run directory looks the same and resumes the same way."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

from mjx_edp.eval import metrics as em
from mjx_edp.run import rundir, runinfo
from mjx_edp.run.checkpoint import EVALUATION_ONLY, Checkpointer, CheckpointError
from mjx_edp.run.config import RunConfig
from mjx_edp.run.sinks import MetricSink
from mjx_edp.run.state import TrainState


def write_json(path: Path, obj) -> None:
    if jax.process_index() != 0:  # several hosts: process 0 writes the run's files
        return
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=str))
    tmp.replace(path)


@dataclasses.dataclass
class RunRecord:
    cfg: RunConfig
    run_dir: Path
    resuming: bool
    info: dict
    ckpt: Checkpointer
    history: list[list[float]] = dataclasses.field(default_factory=list)  # per eval, per seed
    history_steps: list[int] = dataclasses.field(default_factory=list)
    # Ant-maze: [step, per-seed fraction of episodes that flipped the ant] per evaluation that
    # measured it (runs from before it was measured resume without the earlier ones).
    flipped: list[list] = dataclasses.field(default_factory=list)
    sink: MetricSink | None = None
    session: dict | None = None

    @property
    def info_path(self) -> Path:
        return self.run_dir / "run_info.json"

    @staticmethod
    def prepare(cfg: RunConfig, run_dir: Path, agent: dict | None = None) -> None:
        """Process 0: the run directory and its config (and the agent's resolved
        hyper-parameters, `setup.agent_record`), before the other processes follow its choice of
        directory (`experiments.group.train_group`)."""
        if jax.process_index() == 0:
            run_dir.mkdir(parents=True, exist_ok=True)
            record = {"config": cfg.to_dict()}
            if agent is not None:
                record["agent"] = agent
            write_json(run_dir / rundir.CONFIG_FILE, record)

    @classmethod
    def open(cls, cfg: RunConfig, run_dir: Path, resuming: bool) -> RunRecord:
        """Read what an earlier session recorded and open the checkpoints, after `prepare`.
        Every process opens every record, in the same order: orbax's CheckpointManager
        synchronises the processes when it is created."""
        info_path = run_dir / "run_info.json"
        info = json.loads(info_path.read_text()) if resuming and info_path.exists() else {}
        info.update(
            git=runinfo.git_revision(), versions=runinfo.versions(), device=runinfo.device()
        )
        info.setdefault("sessions", [])
        ckpt = Checkpointer(run_dir, keep=cfg.train.keep_checkpoints)
        return cls(cfg, run_dir, resuming, info, ckpt)

    def restore(self, step: int, target: TrainState) -> TrainState:
        state, meta = self.ckpt.restore(step, target)
        if meta.get(EVALUATION_ONLY):
            raise CheckpointError(
                f"{self.run_dir}: checkpoint {step} holds only what evaluation reads (its "
                "optimiser states and target networks are zeros: an evaluation copy); training "
                "cannot resume from it. Resume from the run directory it was copied from, or "
                "train into a new run directory"
            )
        self.history, self.history_steps = meta["eval_history"], meta["eval_steps"]
        self.flipped = meta.get("eval_flipped", [])
        return state

    def open_sink(self, resume_step: int | None) -> None:
        if jax.process_index() == 0:
            self.sink = MetricSink(self.run_dir, resume_step=resume_step if self.resuming else None)

    def start_session(self, session: dict) -> None:
        self.session = session
        self.info["sessions"].append(session)
        write_json(self.info_path, self.info)

    def write(self, step: int, row: dict) -> None:
        if self.sink is not None:
            self.sink.write(step, row)

    def eval_row(self, result: dict, step: int, seconds: float, env_steps: float) -> dict:
        """The `eval/...` metrics of one evaluation (`result`: this run's (seeds, episodes)
        arrays), OMS and RAT over the history so far; updates the learning curve.
        `seconds` and `env_steps` are the whole evaluation program's."""
        cfg = self.cfg
        s = em.summarize(cfg.env.name, result)
        self.history.append([float(x) for x in s.pop("per_seed")])
        self.history_steps.append(step)
        if "flipped_per_seed" in s:
            self.flipped.append([step, [float(x) for x in s.pop("flipped_per_seed")]])
        h = np.asarray(self.history)
        out = {f"eval/{k}": v for k, v in s.items()}
        out["eval/oms"] = float(em.oms(h).mean())
        out["eval/rat"] = float(em.rat(h).mean())
        out["eval/oms_seed_std"] = float(em.oms(h).std())
        out["eval/rat_seed_std"] = float(em.rat(h).std())
        out["eval/seconds"] = seconds
        out["eval/env_steps_per_s"] = env_steps / max(seconds, 1e-9)
        if jax.process_index() == 0:
            runinfo.plot_curve(
                self.run_dir / "learning_curve.png",
                self.history_steps,
                self.history,
                f"{cfg.dataset} {cfg.algo.name} ({cfg.num_seeds} seeds x {cfg.eval.episodes} ep.)",
            )
        return out

    def save(self, step: int, state: TrainState, obs_dim: int, act_dim: int) -> None:
        meta = {
            "step": step,
            "config": self.cfg.to_dict(),
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "eval_history": self.history,
            "eval_steps": self.history_steps,
            "eval_flipped": self.flipped,
        }
        self.ckpt.save(step, state, meta)

    def progress(self, step: int, run_s: float) -> None:
        """Record the session's time up to the checkpoint just saved, so that a session killed
        later (SIGKILL, a machine taken away) still counts the work it kept; `close`
        replaces it with the whole session's."""
        if self.session is not None:
            self.session.update(to_step=step, run_s=round(run_s, 3), closed=False)
            write_json(self.info_path, self.info)

    def close(self, step: int, run_s: float) -> None:
        if self.sink is not None:
            self.sink.close()
        if self.session is not None:
            self.session.update(to_step=step, run_s=round(run_s, 3), closed=True)
            write_json(self.info_path, self.info)
        self.ckpt.close()
