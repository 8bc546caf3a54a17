"""Output files that are never half-written: the one rule every ``tfa`` writer follows.

Rules:
1. A command writes ``run.mcap`` as ``run.part.mcap`` (``partial_path``: same folder, same
   suffix, so tools that pick a format by suffix still do) and renames it over ``run.mcap``
   only once the file is finished. An existing output is replaced atomically: until then it is
   untouched, and a command that fails (a busy port, a full disk, a bad input) leaves it as it
   was.
2. The partial file is created exclusively. One left by a killed run is never overwritten: it
   may be all that is left of that run (``tfa recover`` reads a cut-off MCAP), so the new run
   refuses with a message that says what to do with it.
3. Callers acquire every other resource (ports, Zenoh sessions) before they open the partial
   file, so a failure to acquire one leaves nothing behind.
4. An output that exists and is not a regular file (a device such as ``/dev/null``, a pipe) is
   written in place: there is no file to keep, and renaming over it would replace the device.
   A symbolic link is followed: the file it points to is replaced, the link stays.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from protocol.errors import RecordingError


def partial_path(dst: str | Path) -> Path:
    """Where ``dst`` is written until it is finished: ``run.mcap`` -> ``run.part.mcap``."""
    dst = Path(dst)
    return dst.with_name(f"{dst.stem}.part{dst.suffix}")


def in_place(dst: str | Path) -> bool:
    """Whether ``dst`` is written in place: it exists and is not a regular file (rule 4)."""
    dst = Path(dst)
    return dst.exists() and not dst.is_file()


def _target(dst: str | Path) -> Path:
    """``dst``, or the file it links to (rule 4)."""
    dst = Path(dst)
    return Path(os.path.realpath(dst)) if dst.is_symlink() else dst


def staging_path(dst: str | Path) -> Path:
    """The file actually written until ``dst`` is finished (``dst`` itself when in place)."""
    return Path(dst) if in_place(dst) else partial_path(_target(dst))


def _stale(part: Path, dst: Path) -> RecordingError:
    hint = (f"`tfa recover {part} {dst}` saves what it holds, or delete it"
            if dst.suffix == ".mcap" else "delete it")
    return RecordingError(f"{part} exists: the unfinished output of an earlier run that was "
                          f"stopped before it finished ({hint})")


def open_partial(dst: str | Path) -> IO[bytes]:
    """Creates and opens ``partial_path(dst)`` for writing (rule 2).

    Raises:
        RecordingError: when the folder is missing or not writable, or the partial file exists.
    """
    dst = Path(dst)
    if not dst.resolve().parent.is_dir():
        raise RecordingError(f"cannot write {dst}: folder {dst.parent} does not exist")
    if in_place(dst):
        try:
            return open(dst, "wb")  # the caller closes it
        except OSError as exc:
            raise RecordingError(f"cannot write {dst}: {exc.strerror or exc}") from None
    dst = _target(dst)
    part = partial_path(dst)
    try:
        return open(part, "xb")  # the caller closes it, then commits or discards it
    except FileExistsError:
        raise _stale(part, dst) from None
    except OSError as exc:
        raise RecordingError(f"cannot write {dst}: {exc.strerror or exc}") from None


def commit(dst: str | Path, written: str | Path | None = None) -> None:
    """Renames the finished partial file over ``dst`` (atomic on one file system).

    Args:
        dst: The output.
        written: The file written instead of ``partial_path(dst)`` (``tfa recover`` of a
            partial file into its own output writes ``partial_path`` of that partial file).
    """
    if in_place(dst):
        return
    dst = _target(dst)
    part = partial_path(dst) if written is None else Path(written)
    try:
        os.replace(part, dst)
    except OSError as exc:
        raise RecordingError(f"cannot move {part} to {dst}: {exc.strerror or exc}") from None


def discard(dst: str | Path) -> None:
    """Removes the partial file of ``dst`` (a failed write); no error if it is gone."""
    if not in_place(dst):
        with contextlib.suppress(OSError):
            partial_path(_target(dst)).unlink()


@contextlib.contextmanager
def atomic_output(dst: str | Path) -> Iterator[Path]:
    """Yields the partial path to write ``dst`` to; commits it when the block succeeds.

    The block writes the file by its path (matplotlib, Pillow, ffmpeg). On an exception the
    partial file is removed and ``dst`` is left as it was.

    Raises:
        RecordingError: as ``open_partial``.
    """
    if in_place(dst):  # rule 4: nothing to stage (and opening a pipe twice would end it)
        yield Path(dst)
        return
    open_partial(dst).close()
    try:
        yield staging_path(dst)
    except BaseException:
        discard(dst)
        raise
    commit(dst)


def write_text(dst: str | Path, text: str) -> None:
    """Writes a small text output (JSON, Markdown) by the same rule: partial file, then rename.

    Raises:
        RecordingError: as ``open_partial``.
    """
    with atomic_output(dst) as part:
        part.write_text(text, encoding="utf-8")
