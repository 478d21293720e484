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
            line = lines[i]
            body.append(line[indent:] if line[:indent].strip() == "" else line.lstrip())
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


def test_readme_is_a_front_door():
    """At most about 200 lines, with one picture the package rendered and the two commands."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    assert "](docs/assets/random_tracks.png)" in text
    assert (ROOT / "docs" / "assets" / "random_tracks.png").is_file()
    assert "bash scripts/main.sh" in text and "bash scripts/test.sh" in text


def test_code_fences_are_balanced():
    """Every opening fence has its closing one, so that the parser finds every block."""
    for path in DOC_FILES:
        fences = [ln for ln in path.read_text().splitlines() if FENCE.match(ln)]
        assert len(fences) % 2 == 0, f"{path}: unbalanced code fences"


# ---- the schema table of docs/problems.md against the core ----

INTERVAL = re.compile(r"^`([\[(])\s*([-+0-9.e]+)\s*,\s*([-+0-9.e]+)\s*([\])])`$")


def schema_rows() -> list[dict[str, str]]:
    """The rows of the schema table (``field``, ``unit``, ``default``, ``range``, ``meaning``)."""
    text = (ROOT / "docs" / "problems.md").read_text().split("<!-- schema-table -->", 1)[1]
    lines = text.strip().splitlines()
    keys = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = []
    for line in lines[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        row = dict(zip(keys, cells, strict=True))
        row["field"] = row["field"].strip("`")
        rows.append(row)
    return rows


def leaf_paths(d: dict, prefix: str = "") -> set[str]:
    """Dotted paths of a problem dict's fields (a list of dicts: ``name[i].key``)."""
    out = set()
    for k, v in d.items():
        path = f"{prefix}{k}"
        if isinstance(v, dict):
            out |= leaf_paths(v, path + ".")
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            out.add(path)
            for x in v:
                out |= leaf_paths(x, path + "[i].")
        else:
            out.add(path)
    return out


def full_problem() -> dict:
    """A problem with every section and optional field given."""
    import diffsim_env

    d = diffsim_env.load_problem("random_tracks_mpc").to_dict()
    d["environment"]["obstacles"] = [
        {"center": [1.95, 1.95], "size": [0.02, 0.02]},
        {"center": [-1.95, -1.95], "radius": 0.02},
    ]
    d["robot"]["type"] = "differential_drive"
    d["robot"]["delay_ticks"] = 2
    d["robot"]["motor_damping"] = 0.4
    d["estimator"]["start"] = [0.0, 0.0, 0.0]
    d["controller"]["mpc"]["time_constant"] = 0.05
    # MPC's variants (their defaults are not written back).
    d["controller"]["mpc"].update(
        inner="pi", resolve_every=2, along=1.0, terminal="riccati", block=2
    )
    d["sensors"] = {"noise_pos": 0.01, "noise_angle": 0.03, "enc_angle_noise": 0.005}
    return d


def base_for(field: str) -> dict:
    import diffsim_env

    if field.startswith("controller.mpc"):
        name = "random_tracks_mpc"
    elif field.startswith("randomize"):
        name = "random_tracks"
    else:
        name = "feasible"
    return diffsim_env.load_problem(name).to_dict()


def get(d: dict, path: str):
    for k in path.split("."):
        d = d[k]
    return d


def put(d: dict, path: str, value) -> None:
    *head, last = path.split(".")
    for k in head:
        d = d.setdefault(k, {})
    d[last] = value


def drop(d: dict, path: str) -> None:
    *head, last = path.split(".")
    for k in head:
        d = d.get(k, {})
    d.pop(last, None)


def test_schema_table_lists_every_field():
    import diffsim_env

    written = leaf_paths(diffsim_env.load_problem(full_problem()).to_dict())
    documented = {r["field"] for r in schema_rows()}
    assert written - documented == set(), "fields the core writes that the table lacks"
    assert documented - written == set(), "rows of the table that are not fields"


def test_schema_defaults_are_the_cores():
    """A field left out and the field given its documented default run the same episode; a
    required field left out is an error that names it."""
    import copy

    import yaml

    import diffsim_env

    checked = 0
    for row in schema_rows():
        field, default = row["field"], row["default"]
        if "[i]" in field or not default:
            continue
        base = base_for(field)
        without = copy.deepcopy(base)
        drop(without, field)
        if default == "required":
            with pytest.raises(ValueError, match=re.escape(field.split(".")[-1])):
                diffsim_env.load_problem(without)
            checked += 1
            continue
        literal = default.strip("`")
        try:
            value = get(base, literal)  # the default is another field's value
        except (KeyError, TypeError):
            value = yaml.safe_load(literal)
        given = copy.deepcopy(without)
        put(given, field, value)
        a = diffsim_env.Simulator(diffsim_env.load_problem(without), seed=0).run()
        b = diffsim_env.Simulator(diffsim_env.load_problem(given), seed=0).run()
        assert a == b, f"{field}: the documented default {default} is not the core's"
        checked += 1
    assert checked >= 40


def test_schema_ranges_are_the_cores():
    """A value just outside each documented range is refused, naming the field; a closed end
    of the range is not refused for the field's own sake."""
    import copy

    import diffsim_env

    checked = 0
    for row in schema_rows():
        field = row["field"]
        m = INTERVAL.match(row["range"])
        if m is None or "[i]" in field:
            continue
        lo_kind, lo, hi, hi_kind = m[1], float(m[2]), float(m[3]), m[4]
        base = base_for(field)
        integer = field.split(".")[-1] in ("horizon", "max_iterations", "delay_ticks")
        step = 1 if integer else None
        below = lo if lo_kind == "(" else lo - (step or max(abs(lo), 1.0) * 1e-6)
        above = hi if hi_kind == ")" else hi + (step or max(abs(hi), 1.0) * 1e-6)
        for bad in (below, above):
            d = copy.deepcopy(base)
            put(d, field, int(bad) if integer else bad)
            with pytest.raises(ValueError) as e:
                diffsim_env.load_problem(d)
            assert str(e.value).startswith(field), f"{field} = {bad}: {e.value}"
            checked += 1
        # A closed end is inside: the core may refuse it for another field's sake, not its own.
        for end, kind in ((lo, lo_kind), (hi, hi_kind)):
            if kind not in "[]":
                continue
            d = copy.deepcopy(base)
            put(d, field, int(end) if integer else end)
            try:
                diffsim_env.load_problem(d)
            except ValueError as e:
                own = str(e).startswith(f"{field}: must be")  # not a rule between fields
                assert not own, f"{field} = {end} is in the documented range: {e}"
    assert checked >= 60


def test_log_columns_table_names_every_signal():
    import diffsim_env

    text = (ROOT / "docs" / "problems.md").read_text().split("<!-- log-columns -->", 1)[1]
    table = text.split("\n\n", 1)[0]
    named = set(re.findall(r"`([A-Za-z_0-9]+)`", table))
    named |= {f"P{i}{j}" for i in range(3) for j in range(3)}  # written as P00 ... P22
    assert set(diffsim_env.signals()) - named == set()


def test_cli_page_has_every_command():
    sys.path.insert(0, str(ROOT / "scripts"))
    from docs_hooks import generate

    page = generate("<!-- generated: cli -->")
    from diffsim_env.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    for name in sub.choices:
        assert f"## `diffsim {name}`" in page
    assert "--timesteps" in page  # diffsim train's own parser
