"""Atomic writes: a result file is whole or absent, never half-written (a temporary file in the
same folder, flushed, then renamed over the target)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); on success it is renamed over
    ``path``, on an exception it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically: a temporary file in the same folder, flushed to
    disk, then renamed over ``path`` (a crash leaves the old file or the new one, never half)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_savefig(fig: Any, path: Path, **kw: Any) -> Path:
    """``fig.savefig`` to a temporary file in the same folder, then renamed over ``path``."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kw)
    return Path(path)




def show_progress(progress: bool | None, file: Any = None) -> bool:
    """Whether a progress bar is drawn: ``True`` always, ``False`` never, ``None`` (every
    command's default) only when ``file`` (default ``sys.stderr``, where the bars go) is a
    terminal, so a redirected log holds no bars (issue 27)."""
    if progress is not None:
        return bool(progress)
    import sys

    stream = sys.stderr if file is None else file
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty()) if isatty is not None else False
    except ValueError:  # a closed stream
        return False


def progress_bar(iterable: Any = None, *, progress: bool | None = None, file: Any = None,
                 **kwargs: Any) -> Any:
    """The one way swq-gym draws a progress bar: a ``tqdm`` bar on ``file`` (default
    ``sys.stderr``) shown as :func:`show_progress` says (``kwargs``: tqdm's, e.g. ``desc``,
    ``total``, ``unit``)."""
    from tqdm import tqdm

    return tqdm(iterable, file=file, disable=not show_progress(progress, file), **kwargs)
