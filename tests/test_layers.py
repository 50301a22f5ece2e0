"""The package's layering: evaluation never imports the trainer, the run layer imports neither,
and no package has an import circle (what `import` order would otherwise hide)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mjx_edp"


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Each module's imports of package modules, lazy ones (inside functions) included."""
    mods = {_module(p): p for p in ROOT.rglob("*.py")}
    out = {}
    for name, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                deps.add(node.module)
                deps.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        out[name] = {d for d in deps if d in mods and d != name}
    return out


IMPORTS = _imports()


def _reaches(start: str, stop, within=lambda m: True) -> list[str] | None:
    """A chain of imports from `start` to a module for which `stop` holds, through modules for
    which `within` holds, or None."""
    seen, todo = {start}, [[start]]
    while todo:
        chain = todo.pop()
        for d in sorted(IMPORTS[chain[-1]]):
            if stop(d):
                return chain + [d]
            if d not in seen and within(d):
                seen.add(d)
                todo.append(chain + [d])
    return None


@pytest.mark.parametrize("layer", ["mjx_edp.eval", "mjx_edp.run"])
def test_lower_layers_never_import_the_trainer(layer):
    for m in sorted(IMPORTS):
        if m == layer or m.startswith(layer + "."):
            chain = _reaches(m, lambda d: d.startswith("mjx_edp.train"))
            assert chain is None, " -> ".join(chain)


def test_run_layer_imports_no_evaluation_or_experiments():
    for m in sorted(IMPORTS):
        if m.startswith("mjx_edp.run"):
            chain = _reaches(m, lambda d: d.startswith(("mjx_edp.eval", "mjx_edp.experiments")))
            assert chain is None, " -> ".join(chain)


@pytest.mark.parametrize("package", ["mjx_edp.data", "mjx_edp.run", "mjx_edp.eval"])
def test_no_import_circle(package):
    inside = {m for m in IMPORTS if m.startswith(package + ".")}
    for m in sorted(inside):
        chain = _reaches(m, lambda d, m=m: d == m, within=inside.__contains__)
        assert chain is None, " -> ".join(chain)


def test_importing_the_evaluator_loads_no_trainer_module():
    code = (
        "import sys, mjx_edp.eval.batch, mjx_edp.eval.__main__, mjx_edp.run.checkpoint\n"
        "print(sorted(m for m in sys.modules if m.startswith('mjx_edp.train')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
