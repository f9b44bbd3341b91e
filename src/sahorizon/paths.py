"""Paths as result rows record them: relative to the project root, so rows can be committed.

The project root is the working directory the commands run from (configs and the README name
``runs/...``, ``artifacts/...`` relative to it). A path inside it is written relative; a path
outside it stays as given (it cannot be made portable).
"""

from __future__ import annotations

import os
from pathlib import Path


def project_path(path: str | os.PathLike[str]) -> str:
    """``path`` relative to the project root when it lies inside it, POSIX-style; else unchanged."""
    p = Path(path)
    root = Path.cwd().resolve()
    resolved = p.resolve() if p.is_absolute() or p.exists() or ".." in p.parts else root / p
    try:
        return resolved.relative_to(root).as_posix()
    except ValueError:
        return str(path)
