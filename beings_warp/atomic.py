"""Writing a file so that readers see the old version or the new one, never half of one, even while other
processes or threads (`beings eval --workers N` filling one cache) write the same path.

Each writer writes its own hidden sibling and renames it over the target (os.replace is atomic on one
file system); the last rename wins, and every version is whole.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path


def private_sibling(path: Path, suffix: str = ".part") -> Path:
    """A file next to `path` that no other process or thread writes: `.<name>.<pid>-<thread><suffix>` (give
    the suffix numpy expects, e.g. ".part.npy", where a writer appends its own)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}-{threading.get_ident()}{suffix}")


def replace_from(tmp: Path, path: Path) -> Path:
    """Move a finished private sibling over `path`; the sibling is removed if the move fails."""
    try:
        os.replace(tmp, path)
    except OSError:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(path)


def write_text(path: Path, text: str) -> Path:
    """Write `text` to `path` through a private sibling, so a reader (or a run cut short) sees a whole file."""
    tmp = private_sibling(path)
    tmp.write_text(text)
    return replace_from(tmp, path)
