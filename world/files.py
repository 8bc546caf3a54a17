"""Atomic file writes: a reader (or a crash) sees the old file or the whole new one.

Rules:
1. ``write_atomic`` writes to a unique temporary sibling (same folder, so the rename is on
   one file system), flushes it to disk unless told not to (``durable=False``: a writer on a
   timed loop, where an fsync could stall it), then renames it over the target. On any
   failure the temporary file is removed and the target is left as it was.
2. Used by every writer that replaces a file it did not create in one go: the world's
   snapshot, and ``tfa sweep``'s runs, tables, summaries and plots.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def write_atomic(path: Path, data: str | bytes, *, durable: bool = True) -> None:
    """Writes ``data`` (text as UTF-8) to ``path`` atomically (rule 1); with ``durable`` it
    is on disk before the rename.

    Raises:
        OSError: when the folder is not writable.
    """
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
