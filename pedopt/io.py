"""Atomic file output: a killed process never leaves a truncated result file."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from pedopt.errors import UserError

_PROBE_BYTES = 4096  # a block: a full disk fails the probe, not only a read-only one


def _staged(path: Path, write: Callable[[Path], None]) -> Path:
    """``write`` a complete, synced temporary file beside ``path``; return its name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600 files; results are meant to be shared like any other file
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp_path, 0o666 & ~umask)
        write(tmp_path)
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return tmp_path


def _atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Write via ``write(tmp)`` to a temporary file beside ``path``, then rename it."""
    path = Path(path)
    tmp_path = _staged(path, write)
    try:
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return path


def atomic_write_files(files: Mapping[str | os.PathLike, bytes]) -> list[Path]:
    """Write several files so that either all of them are replaced or none is.

    Every file is first written and synced under a temporary name; only when all
    of them are complete are they renamed into place. A failed write (a full
    disk) therefore leaves every old file untouched. The renames themselves need
    no space and follow each other immediately, so only a hard kill in between
    can mix old and new files.
    """
    staged: list[tuple[Path, Path]] = []
    try:
        for path, data in files.items():
            path = Path(path)
            staged.append((_staged(path, lambda p, d=data: p.write_bytes(d)), path))
        for tmp_path, path in staged:
            os.replace(tmp_path, path)
    except BaseException:
        for tmp_path, _ in staged:
            tmp_path.unlink(missing_ok=True)
        raise
    return [path for _, path in staged]


def _nearest_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_writable(path: str | os.PathLike, *, option: str, folder: bool = False) -> Path:
    """Refuse (:class:`UserError`) an output that could not be written, before any work.

    ``path`` is a file to write (``folder=False``) or a folder to create or fill.
    The nearest existing folder on its way must be a folder, and a small file must
    be creatable (and is removed) there: this catches a path inside an existing
    file, a read-only folder or file system, and a full disk.
    """
    path = Path(path)
    if path.exists() and folder and not path.is_dir():
        raise UserError(f"{option} {path}: this is a file; expected a folder (new or existing)")
    if path.is_dir() and not folder:
        raise UserError(f"{option} {path}: this is a folder; expected a file name")
    start = path if folder else path.parent
    base = _nearest_existing(start.absolute())
    if not base.is_dir():
        raise UserError(
            f"{option} {path}: {base} is a file, so nothing can be written inside it; "
            "expected a path in a folder"
        )
    try:
        fd, probe = tempfile.mkstemp(prefix=".pedopt-write-probe.", dir=base)
        try:
            os.write(fd, b"\0" * _PROBE_BYTES)
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        raise UserError(
            f"{option} {path}: cannot write in {base} ({exc.strerror or exc}); expected a "
            "writable folder with free space"
        ) from None
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return _atomic(path, lambda p: p.write_text(text, encoding="utf-8"))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return _atomic(path, lambda p: p.write_bytes(data))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def atomic_write_csv(path: str | os.PathLike, frame: pd.DataFrame, **kwargs: Any) -> Path:
    """Write a DataFrame as CSV (no index unless asked) to ``path`` atomically."""
    kwargs.setdefault("index", False)
    return _atomic(path, lambda p: frame.to_csv(p, **kwargs))


def atomic_savefig(path: str | os.PathLike, fig: Any, **kwargs: Any) -> Path:
    """Save a matplotlib figure to ``path`` atomically (format from the suffix)."""
    suffix = Path(path).suffix.lstrip(".") or "png"
    kwargs.setdefault("dpi", 120)
    return _atomic(path, lambda p: fig.savefig(p, format=suffix, **kwargs))
