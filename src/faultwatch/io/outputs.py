"""Output written whole or not at all: atomic files and directories.

:func:`write_atomic` writes a file under a temporary name and renames it;
:func:`staging_dir` and :func:`publish_dir` do the same for a directory (the
scale-out and fleet outputs), so a failed or re-run task never leaves half a
result.

May import: the standard library and :mod:`faultwatch.exceptions`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..exceptions import DataError

__all__ = ["publish_dir", "staging_dir", "write_atomic"]


def staging_dir(output: Path, marker: str) -> Path:
    """A fresh hidden directory beside ``output`` to write a result into.

    ``output`` may not exist yet, be empty, or be an earlier result of the same
    kind (it holds ``marker``); anything else is refused, so that a run never
    replaces a folder it did not write. :func:`publish_dir` then swaps the
    finished directory in, so a failed run leaves no partial output.
    """
    import uuid

    if output.exists() and (
        not output.is_dir()
        or (any(output.iterdir()) and not (output / marker).exists())
    ):
        raise DataError(
            f"{output} exists and is not an earlier faultwatch output of this kind; "
            "remove it or choose another -o."
        )
    output.parent.mkdir(parents=True, exist_ok=True)
    temporary = output.with_name(f".{output.name}.incomplete-{uuid.uuid4().hex[:8]}")
    temporary.mkdir()
    return temporary


def publish_dir(temporary: Path, output: Path) -> None:
    """Replace ``output`` by the finished ``temporary`` directory."""
    import os
    import shutil

    if output.exists():
        shutil.rmtree(output)
    os.replace(temporary, output)


def write_atomic(path: Path, writer: Any) -> None:
    """``writer(temporary)`` then rename to ``path``: a task re-run after its
    worker died replaces a whole file, never half of one."""
    import os
    import uuid

    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex}")
    writer(temporary)
    os.replace(temporary, path)
