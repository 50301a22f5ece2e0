"""Which sample of a dataset recipe this machine makes, per CPU instruction set XLA may use.

    python scripts/samples_by_isa.py hopper-medium [--isas native AVX SSE4_2] [--json f.json]
        [--transitions N]

Generates DATASET (MuJoCo C physics, the behaviour policy on the CPU, the default seed and
size, or N transitions) once per instruction set, each in a fresh process with
`XLA_FLAGS=--xla_cpu_max_isa=ISA` (`native`: no cap) and its own temporary cache, and prints
what tells the samples apart (`report.sample_id`: transitions, episodes, behaviour score) beside
docs/datasets.md's row.
The recipe is deterministic for one instruction set; the policy's last-bit differences between
instruction sets (FMA, vector width) grow, in chaotic episodes, into another sample.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mjx_edp.experiments.report import documented_datasets, sample_id  # noqa: E402

_INFO = (
    "import json, sys; from mjx_edp.data.__main__ import info; i = info(sys.argv[1]); "
    "print(json.dumps({k: i[k] for k in ('transitions', 'episodes', 'normalized_score')} "
    "| {'isa': i['metadata'].get('generator/policy_isa', '')}))"
)


def sample(name: str, isa: str, transitions: int | None = None) -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    flags = env.get("XLA_FLAGS", "")
    if isa != "native":
        env["XLA_FLAGS"] = f"{flags} --xla_cpu_max_isa={isa}".strip()
    with tempfile.TemporaryDirectory() as cache:
        env["MJX_EDP_DATA_DIR"] = cache
        gen = [sys.executable, "-m", "mjx_edp.data", "generate", name, "--backend", "c"]
        gen += ["--transitions", str(transitions)] if transitions else []
        _run(gen, env, f"generating {name} (cap {isa})")
        out = _run([sys.executable, "-c", _INFO, name], env, f"reading {name}")
    return json.loads(out.strip().splitlines()[-1])


def _run(cmd: list[str], env: dict, what: str) -> str:
    p = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        tail = "\n".join(p.stderr.strip().splitlines()[-5:])
        raise SystemExit(f"samples_by_isa.py: {what} failed (exit {p.returncode}):\n{tail}")
    return p.stdout


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("dataset")
    p.add_argument("--isas", nargs="+", default=["native", "AVX", "SSE4_2"])
    p.add_argument("--json", help="also write the rows here")
    p.add_argument("--transitions", type=int, help="fewer than the recipe's size (a quick look)")
    args = p.parse_args(argv)
    doc = documented_datasets(ROOT / "docs" / "datasets.md").get(args.dataset)
    if args.transitions:
        doc = None  # a shorter file is not the documented sample
    print("| cap | policy ISA | transitions | episodes | behaviour | docs/datasets.md's sample |")
    print("|---|---|---:|---:|---:|---|")
    rows = []
    for isa in args.isas:
        s = sample(args.dataset, isa, args.transitions)
        same = doc is not None and sample_id(s) == sample_id(doc)
        rows.append({"cap": isa, **s, "same_as_docs": same})
        print(
            f"| {isa} | {s['isa']} | {s['transitions']} | {s['episodes']} | "
            f"{s['normalized_score']:.1f} | {'yes' if same else 'no'} |",
            flush=True,
        )
    if doc is not None:
        print(f"docs/datasets.md: {doc}")
    if args.json:
        Path(args.json).write_text(json.dumps({"dataset": args.dataset, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
