"""No tracked text file refers to the developers' work history: numbered work sessions, internal
documents a reader cannot open (sections of the internal spec and style guide) or tracker issue
numbers. Code, comments and docs cite the papers and the project's own docs instead.

The pattern is assembled from pieces so that this file does not match it itself. Needs git and a
checkout (skipped in an sdist).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_PIECES = (
    "ses" + r"sions? [0-9]",  # numbered work sessions
    "SP" + "EC \u00a7",  # sections of the internal spec
    "STY" + "LE lesson",  # the internal style guide's lessons
    "iss" + r"ues? [0-9]",  # tracker issue numbers
)
PATTERN = re.compile("|".join(_PIECES), re.IGNORECASE)

# Not text: never scanned (a NUL byte or undecodable UTF-8 also marks a file as binary).
BINARY_SUFFIXES = set(
    ".png .jpg .jpeg .gif .pdf .svg .ico .npz .npy .h5 .hdf5 .pkl .pickle .msgpack"
    " .gz .tgz .zip .tar .xz .bz2 .zst .so .pyc .whl .bin .ckpt".split()
)


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs git and the repository's .git (not in an sdist)")
    result = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=False)
    if result.returncode != 0:
        pytest.skip(f"git ls-files failed: {result.stderr.decode(errors='replace').strip()}")
    names = [n for n in result.stdout.decode("utf-8", errors="surrogateescape").split("\0") if n]
    return [ROOT / n for n in names]


def _text(path: Path) -> str | None:
    if path.suffix.lower() in BINARY_SUFFIXES or not path.is_file():
        return None  # binary, or tracked but deleted / a submodule in this checkout
    raw = path.read_bytes()
    if b"\0" in raw:
        return None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return None


def find_mentions(paths) -> list[str]:
    """`file:line: text` for every line of the given text files that matches the pattern."""
    hits = []
    for path in paths:
        text = _text(path)
        if text is None:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if PATTERN.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:160]}")
    return hits


def test_pattern_catches_each_form():
    for piece in (
        "ses" + "sion 5",
        "Ses" + "sions 12",
        "SP" + "EC \u00a71.3",
        "sty" + "le lesson 4",
        "iss" + "ue 6",
        "Iss" + "ues 4",
    ):
        assert PATTERN.search(f"as in {piece} here"), piece
    for fine in ("a training session", "scope='session'", "run_info's sessions", "the spec of"):
        assert not PATTERN.search(fine), fine


def test_no_development_history_in_tracked_files():
    hits = find_mentions(_tracked_files())
    assert not hits, (
        f"{len(hits)} mentions of work sessions, internal documents or issue numbers "
        "(cite the paper or docs/ instead, keep a measurement's date and device):\n"
        + "\n".join(hits)
    )
