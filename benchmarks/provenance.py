"""Where a stored benchmark result comes from."""

import subprocess
from pathlib import Path


def git_revision() -> str:
    """The checkout's short revision, with `-dirty` when it has uncommitted changes."""
    here = Path(__file__).parent
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=here)
    dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, cwd=here)
    return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
