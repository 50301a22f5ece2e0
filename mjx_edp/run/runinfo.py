"""What every run records about where it ran: git revision, package versions,
device, and compile time apart from run time; plus the learning-curve plot."""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np

PACKAGES = (
    "jax",
    "jaxlib",
    "mujoco",
    "mujoco-mjx",
    "flax",
    "optax",
    "orbax-checkpoint",
    "hydra-core",
    "numpy",
    "gymnasium",
)


def git_revision() -> dict:
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "mjx_edp"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"revision": None, "dirty": None}
    return {"revision": rev or None, "dirty": bool(dirty)}


def provenance(script: str, argv: list[str] | None = None) -> dict:
    """When and by which command a benchmark's (or a diagnostic script's) result was measured,
    the first keys of its JSON: `python benchmarks/<script> ARGS` (`scripts/` for those), with
    XLA_FLAGS where set (they change the programs: command buffers, deterministic ops)."""
    args = sys.argv[1:] if argv is None else list(argv)
    where = Path(script).resolve().parent.name  # benchmarks or scripts
    cmd = shlex.join(["python", f"{where}/{os.path.basename(script)}", *args])
    if os.environ.get("XLA_FLAGS"):
        cmd = f"XLA_FLAGS={shlex.quote(os.environ['XLA_FLAGS'])} {cmd}"
    return {"date": time.strftime("%Y-%m-%d"), "command": cmd}


def benchmark_device() -> tuple[dict, str]:
    """The device keys of a benchmark's JSON (`scripts/speed_tables.py` names the device from
    them), and the line its printout starts with."""
    dev, cores = jax.devices()[0], os.cpu_count()
    keys = {
        "device": f"{dev.device_kind} ({dev.platform}, {cores} cores)",
        "device_kind": dev.device_kind,
        "platform": dev.platform,
        "cpu_count": cores,
    }
    return (
        keys,
        f"device: {dev.device_kind} ({dev.platform}), {cores} CPU cores, jax {jax.__version__}",
    )


def finish_benchmark(lines: list[str], report: dict, out: str | None) -> None:
    """Print a benchmark's lines; write its JSON to `out` where given."""
    print("\n" + "\n".join(lines))
    if out:
        with open(out, "w") as f:
            json.dump(report, f, indent=2)


def versions() -> dict:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = None
    return out


def device() -> dict:
    devs = jax.devices()
    return {
        "backend": jax.default_backend(),
        "devices": [str(d) for d in devs],
        "device_kind": devs[0].device_kind,
        "count": len(devs),
    }


def plot_curve(path: Path, steps, scores, title: str, ylabel="normalized score") -> None:
    """scores: (evaluations, seeds). Mean over seeds with a ±std band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores = np.asarray(scores, np.float64).reshape(len(steps), -1)
    mean, std = scores.mean(1), scores.std(1)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(steps, mean, "o-", ms=3)
    if scores.shape[1] > 1:
        ax.fill_between(steps, mean - std, mean + std, alpha=0.25)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
