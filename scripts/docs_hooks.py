"""MkDocs hooks (mkdocs.yml ``hooks:``): the generated parts of the documentation pages.

A page asks for one with an HTML comment on a line of its own, which GitHub's renderer hides:

- ``<!-- generated: cli -->``: ``diffsim --help`` and every command's ``--help``, as argparse
  prints them (the page and the help are one text);
- ``<!-- generated: env ID -->``: the spaces of environment ``ID`` as an instance declares
  them, then its class docstring (the reference a user reads instead of the code);
- ``<!-- generated: problems -->`` and ``<!-- generated: models -->``: the bundled problems
  and trained models, from the package's ``problems/`` and ``models/`` folders.

Everything comes from the installed package, so the pages cannot drift from it.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import os
import re
from collections.abc import Callable

MARKER = re.compile(r"^<!-- generated: (\w+)(?: ([^ ]+))? -->$", re.MULTILINE)


def cli_help_texts() -> list[tuple[str, str]]:
    """``(command, help text)`` for ``diffsim`` and each of its commands, 80 columns wide."""
    from diffsim_env import cli
    from diffsim_env import train as train_module

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "80"
    try:
        parser = cli.build_parser()
        texts = [("diffsim", parser.format_help())]
        sub = next(a for a in parser._actions if a.dest == "command")
        for name, p in sub.choices.items():
            if name == "train":  # main() hands it to the training script's own parser
                p = train_module.build_parser()
            texts.append((f"diffsim {name}", p.format_help()))
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    return texts


def _cli(_: str | None) -> str:
    parts = []
    for command, text in cli_help_texts():
        parts.append(f"## `{command}`\n\n```text\n{text.rstrip()}\n```\n")
    return "\n".join(parts)


def _space(space) -> str:
    return f"`{space!r}`".replace("\n", " ")


def _env(env_id: str | None) -> str:
    import gymnasium as gym

    kwargs = [({}, "")]
    if env_id == "DiffDriveWheels-v0":
        kwargs.append(({"residual": True}, "`residual=True`"))
    rows = []
    for kw, label in kwargs:
        env = gym.make(f"diffsim_env:{env_id}", **kw)
        u = env.unwrapped
        rows.append(
            f"| Action space{' (' + label + ')' if label else ''} | {_space(env.action_space)} |"
        )
        shape = env.observation_space.shape
        rows.append(
            f"| Observation space{' (' + label + ')' if label else ''} | "
            f"`Box(float32)` of shape `{shape}` |"
        )
        env.close()
    doc = inspect.cleandoc(type(u).__doc__ or "")
    head = (
        "| | |\n|---|---|\n"
        + "\n".join(rows)
        + f'\n| Import | `gymnasium.make("diffsim_env:{env_id}")` |'
        + f"\n| Class | `{type(u).__module__}.{type(u).__name__}` |\n"
    )
    return head + "\n" + doc + "\n"


def _first_comment(path) -> str:
    """The first sentence of a YAML file's opening comment, as one line (shortened at a
    clause boundary when long)."""
    lines = []
    for line in path.read_text().splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("# ").strip())
    text = " ".join(lines)
    m = re.search(r"\.( |$)", text)
    text = text[: m.start() + 1] if m else text
    if len(text) > 220:  # a long first sentence: up to a clause boundary
        cut = max(text.rfind(sep, 0, 220) for sep in (", ", "; ", ": "))
        text = text[:cut] + " ..."
    return text.replace("|", "\\|")


def _problems(_: str | None) -> str:
    import diffsim_env

    rows = [
        "| name | controller | estimator | randomized | ticks | what it is (the file's comment) |",
        "|---|---|---|---|---|---|",
    ]
    for name in diffsim_env.bundled_problems():
        p = diffsim_env.load_problem(name)
        est = p.to_dict()["estimator"]["type"]
        rows.append(
            f"| `{name}` | {p.controller_type} | {est} | {'yes' if p.randomized else 'no'} "
            f"| {p.n_ticks}{' (base; each episode its own)' if p.randomized else ''} "
            f"| {_first_comment(diffsim_env.problem_path(name))} |"
        )
    return "\n".join(rows) + "\n"


def _models(_: str | None) -> str:
    import yaml

    import diffsim_env

    rows = [
        "| name | algorithm | environment | problem | trained steps | model from step | "
        "validation cost | files |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in diffsim_env.bundled_models():
        folder = diffsim_env.model_path(name).parent
        cfg = yaml.safe_load((folder / "config.yaml").read_text())
        t = cfg.get("trained", {})
        files = ", ".join(f"`{f.name}`" for f in sorted(folder.iterdir()))
        rows.append(
            f"| `{name}` | {cfg['algo']} | {cfg['env_id']} | "
            f"`{cfg['env_kwargs'].get('problem', 'empty')}` | {t.get('timesteps', '-'):,} | "
            f"{t.get('model_from_step', '-'):,} | {t.get('validation_cost', float('nan')):.6f} | "
            f"{files} |"
        )
    return "\n".join(rows) + "\n"


GENERATORS: dict[str, Callable[[str | None], str]] = {
    "cli": _cli,
    "env": _env,
    "problems": _problems,
    "models": _models,
}


def generate(markdown: str) -> str:
    """``markdown`` with every ``<!-- generated: ... -->`` marker replaced."""

    def one(m: re.Match[str]) -> str:
        kind, arg = m.group(1), m.group(2)
        if kind not in GENERATORS:
            raise ValueError(f"unknown generated block {kind!r}")
        with contextlib.redirect_stdout(io.StringIO()):
            return GENERATORS[kind](arg)

    return MARKER.sub(one, markdown)


def on_page_markdown(markdown: str, page, config, files) -> str:
    """MkDocs event: fill in the generated blocks of a page."""
    return generate(markdown)
