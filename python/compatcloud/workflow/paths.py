"""Output paths checked before any work: a file (or directory) that can be written where
it is asked for, with a suffix its writer knows.

:func:`check_output` is what every output option of the command line, every output key
of a scene and :func:`compatcloud.workflow.packing.pack` go through: a run that would
fail to write its results after computing them fails before starting instead, with an
:class:`~compatcloud.errors.InputError` naming the option or key.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError

__all__ = ["check_output", "plot_suffixes"]


@functools.lru_cache(maxsize=1)
def plot_suffixes() -> tuple[str, ...]:
    """The suffixes a figure can be written as (``.png``, ``.pdf``, ``.svg``, …): the file
    types matplotlib's Agg canvas saves, which the figures of
    :mod:`compatcloud.workflow.plots` use."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return tuple(sorted(f".{kind}" for kind in FigureCanvasAgg.get_supported_filetypes()))


def check_output(
    path,
    argument: str,
    *,
    suffixes: Sequence[str] | None = None,
    directory: bool = False,
    what: str = "",
    label: str | None = None,
) -> Path:
    """``path`` as a Path, after checking that it can be written: InputError naming
    ``argument`` otherwise.

    A file (``directory=False``): not an existing directory, not an existing file that
    cannot be overwritten, its suffix (compared in lower case) one of ``suffixes`` when
    given, and its folder a writable directory or one that can be created (its nearest
    existing ancestor is a writable directory). A directory (``directory=True``): an
    existing writable directory or one that can be created. ``what`` names the writer in
    the suffix message (e.g. "a figure"); the message starts with ``label`` and the path
    (``label`` None: the argument; "": the path alone). Nothing is created.
    """
    path = Path(path)
    where = f"{argument if label is None else label} {path}".strip()
    if directory:
        if path.exists() and not path.is_dir():
            raise InputError(f"{where}: a file, not a directory", argument=argument)
        _check_writable(path, where, argument)
        return path
    if path.is_dir():
        raise InputError(f"{where}: a directory, not a file", argument=argument)
    if suffixes is not None:
        known = tuple(s.lower() for s in suffixes)
        if path.suffix.lower() not in known:
            found = f"'{path.suffix}'" if path.suffix else "no suffix"
            raise InputError(
                f"{where}: {what or 'this output'} is written as {', '.join(known)}; "
                f"the path has {found}",
                argument=argument,
            )
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{where}: the file exists and cannot be overwritten", argument=argument)
    _check_writable(path.parent, where, argument)
    return path


def _check_writable(folder: Path, where: str, argument: str) -> None:
    """InputError unless ``folder`` is a directory files can be created in, or can be
    made under its nearest existing ancestor, which must be such a directory."""
    existing = folder
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(
            f"{where}: cannot create the directory {folder}: {existing} is a file",
            argument=argument,
        )
    reason = _cannot_write_in(existing)
    if reason is not None:
        made = "" if existing == folder else f" (to create {folder})"
        raise InputError(f"{where}: cannot write in {existing}{made}: {reason}", argument=argument)


def _cannot_write_in(folder: Path) -> str | None:
    """Why no file can be created in the directory ``folder``, or None when one can.

    The permission bits say it for most users; an unnamed temporary file, removed at
    once, says it for the rest (a read-only file system, a pseudo file system, root)."""
    if not os.access(folder, os.W_OK | os.X_OK):
        return "permission denied"
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        return error.strerror or type(error).__name__
    return None
