"""Where a run lives, and the rule that keeps runs from overwriting each other.

- `run_dir=PATH` (or `name=NAME`, meaning `runs_root/NAME`) names the run. If PATH holds no run
  yet, a new run starts there. If it holds a run with the same configuration (everything except
  `train.steps`, so a finished run can also be extended), the run **resumes** from its latest
  checkpoint: re-running a killed command continues it. If it holds a different run, or files that
  are not a run, the command stops with an error and touches nothing.
- Neither given: a new directory `runs_root/<dataset>-<algo>-seed<seed>-<UTC time>` (suffixed
  `-1`, `-2`, ... if taken) — a fresh run every time, never an old one.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from mjx_edp.run.config import ConfigError, RunConfig

CONFIG_FILE = "config.json"


def _diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    keys = sorted(set(a) | set(b))
    out = []
    for k in keys:
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} -> {vb!r}")
    return out


def choose(cfg: RunConfig, agent: dict | None = None) -> tuple[Path, bool]:
    """(run directory, resuming?) for a resolved config, following the module's rule. `agent`:
    the agent's resolved hyper-parameters (`setup.agent_record`); a run that recorded its own
    resumes only if they agree (a preset may change between versions; runs from before the
    record existed are compared by their config alone)."""
    explicit = cfg.run_dir or (str(Path(cfg.runs_root) / cfg.name) if cfg.name else None)
    if explicit is None:
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        base = Path(cfg.runs_root) / f"{cfg.dataset}-{cfg.algo.name}-seed{cfg.seed}-{stamp}"
        path, k = base, 0
        while path.exists():
            k += 1
            path = base.with_name(f"{base.name}-{k}")
        return path, False
    path = Path(explicit)
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return path, False
    if not path.is_dir():
        raise ConfigError(f"run_dir={explicit}: exists and is not a directory")
    f = path / CONFIG_FILE
    if not f.is_file():
        raise ConfigError(
            f"run_dir={explicit}: holds files but no {CONFIG_FILE}, so it is not a run; "
            "choose another run_dir"
        )
    try:
        record = json.loads(f.read_text())
        old = RunConfig.from_stored(record["config"])
    except (json.JSONDecodeError, KeyError, ValueError, TypeError) as e:
        raise ConfigError(f"{f}: unreadable ({e}); choose another run_dir") from None
    diff = _diff(old.identity(), cfg.identity())
    if diff:
        raise ConfigError(
            f"run_dir={explicit} holds a different run ({'; '.join(diff[:5])}); to resume it "
            "repeat its command, or choose another run_dir/name for a new run"
        )
    old_agent = record.get("agent")
    if agent is not None and isinstance(old_agent, dict):
        diff = _diff(old_agent, agent, "agent.")
        if diff:
            raise ConfigError(
                f"run_dir={explicit} was trained with other agent settings than "
                f"{cfg.algo.name}'s preset now gives ({'; '.join(diff[:5])}); to resume it "
                "set its values as algo.FIELD=VALUE, or choose another run_dir/name for a new run"
            )
    return path, True


def check_data(run_dir: Path, resuming: bool, digest: str, dataset: str | None) -> None:
    """Refuse to resume a run on other data than its last session trained on (`data_digest` in
    run_info.json's sessions; runs from before it was recorded are not checked). Before any file
    of the run is written."""
    info_path = run_dir / "run_info.json"
    if not resuming or not info_path.exists():
        return
    sessions = json.loads(info_path.read_text()).get("sessions", [])
    seen = [s["data_digest"] for s in sessions if s.get("data_digest")]
    if seen and seen[-1] != digest:
        raise ConfigError(
            f"{run_dir} was trained on other data than {dataset or 'this dataset'} is here "
            f"(content digest {seen[-1]}, now {digest}): the file was regenerated as another "
            "sample (a CPU of another instruction set, docs/datasets.md 'Samples and CPUs') or "
            "replaced. Resume it with the file it started on, or start a new run (another "
            "run_dir= or name=)"
        )
