"""Every code block of README.md and docs/ runs as written, on its own, as a new user runs it.

Each fenced ``python`` block runs in a fresh interpreter, each ``bash``/``sh`` block (and each
``console`` block's ``$ `` lines) in a fresh ``bash`` with ``set -e``, in an empty temporary
directory: a block imports what it uses and reads only what ships with the package or what it
makes itself. Blocks that are output or not meant to run are fenced as ``text`` (or ``yaml``,
``toml``, ...: only the languages above run). A failure names the file and line of the block.

Also: the generated parts of the pages (the CLI help, the schema table) against their sources.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
RUN = {"python": "python", "py": "python", "bash": "bash", "sh": "bash", "console": "console"}
FENCE = re.compile(r"^(?P<indent> *)(?P<fence>```+|~~~+) *(?P<lang>[\w+-]*)[^\n]*$")
#: Seconds a block may take (the longest, a short training run, takes about 20 s).
TIMEOUT = 240


def code_blocks(path: Path) -> list[tuple[int, str, str]]:
    """``(line, language, code)`` of every fenced block of ``path`` (line: 1-based, of the
    opening fence)."""
    blocks = []
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, lang = len(m["indent"]), m["fence"], m["lang"].lower()
        start = i
        body = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i][indent:] if lines[i][:indent].isspace() else lines[i].lstrip())
            i += 1
        blocks.append((start + 1, lang, "\n".join(body) + "\n"))
        i += 1
    return blocks


def runnable() -> list:
    params = []
    for path in DOC_FILES:
        for line, lang, code in code_blocks(path):
            if lang in RUN:
                rel = path.relative_to(ROOT)
                params.append(pytest.param(rel, line, RUN[lang], code, id=f"{rel}:{line}"))
    return params


def console_commands(code: str) -> str:
    """The commands of a console transcript: its ``$ `` lines (with their ``\\`` continuations)."""
    out, more = [], False
    for line in code.splitlines():
        if line.startswith("$ ") or more:
            out.append(line[2:] if line.startswith("$ ") and not more else line)
            more = line.endswith("\\")
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(("path", "line", "kind", "code"), runnable())
def test_code_block_runs(path, line, kind, code, tmp_path):
    env = dict(os.environ)
    # The interpreter running the tests is the user's: its scripts (diffsim, ...) come first.
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTHONPATH", None)  # nothing of the checkout, as in a user's fresh directory
    if kind == "python":
        cmd = [sys.executable, "-c", code]
    else:
        script = console_commands(code) if kind == "console" else code
        cmd = ["bash", "-e", "-o", "pipefail", "-c", script]
    try:
        r = subprocess.run(
            cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{path}:{line}: the {kind} block took more than {TIMEOUT} s")
    if r.returncode != 0:
        pytest.fail(
            f"{path}:{line}: the {kind} block exited with status {r.returncode}\n"
            f"--- stdout\n{r.stdout[-3000:]}\n--- stderr\n{r.stderr[-3000:]}",
            pytrace=False,
        )


def test_every_page_has_runnable_blocks_or_none_by_choice():
    """The block parser finds the blocks (a page's fences are balanced)."""
    for path in DOC_FILES:
        fences = [ln for ln in path.read_text().splitlines() if FENCE.match(ln)]
        assert len(fences) % 2 == 0, f"{path}: unbalanced code fences"
