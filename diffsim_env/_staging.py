"""All-or-nothing outputs: write every file of a command into a staging directory, then move
them into place only when all of them were written, and undo the moves if one fails."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path


def _missing_dirs(path: Path) -> list[Path]:
    """The directories ``path.mkdir(parents=True)`` would create, outermost first."""
    missing = []
    p = path
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing[::-1]


def _remove_empty(dirs: Sequence[Path]) -> None:
    for d in reversed(dirs):
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def staged_outputs(out_dir: Path, targets: Sequence[str]) -> Iterator[dict[str, Path]]:
    """Write outputs into a staging directory and move them into place only if all succeed.

    Yields a mapping from each relative target (e.g. ``"visualize/run.pdf"``) to the staging
    path to write. When the block succeeds, every target directory is made first (an
    unwritable one fails before any file is moved), then each staged file replaces its target;
    if a move fails, the files already moved are taken back and the old ones restored. On any
    failure nothing is left: no new file, no staging directory, no directory this call made.
    """
    out_dir = Path(out_dir)
    created = _missing_dirs(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".diffsim-", dir=out_dir))
    except OSError:
        _remove_empty(created)
        raise
    ok = False
    try:
        paths = {t: stage / t for t in targets}
        for p in paths.values():
            p.parent.mkdir(parents=True, exist_ok=True)
        yield paths
        finals = {t: out_dir / t for t in targets}
        for final in finals.values():
            for d in _missing_dirs(final.parent):
                d.mkdir()
                created.append(d)
            if not final.parent.is_dir():
                raise NotADirectoryError(
                    f"{final.parent}: is not a directory, cannot write {final.name} there"
                )
            if final.is_dir():
                raise IsADirectoryError(f"{final}: is a directory, cannot write the output there")
        backups: dict[Path, Path] = {}
        moved: list[Path] = []
        try:
            for i, (target, staged) in enumerate(paths.items()):
                final = finals[target]
                if final.exists():
                    backup = stage / f".backup-{i}"
                    os.replace(final, backup)
                    backups[final] = backup
                os.replace(staged, final)
                moved.append(final)
        except BaseException:
            for final in moved:
                with contextlib.suppress(OSError):
                    final.unlink()
            for final, backup in backups.items():
                with contextlib.suppress(OSError):
                    os.replace(backup, final)
            raise
        ok = True
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if not ok:
            _remove_empty(created)
