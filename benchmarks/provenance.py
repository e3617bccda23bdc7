"""Where a stored benchmark result comes from: the checkout's revision, what was uncommitted, and a fingerprint of
the code that made it."""

import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def git_revision() -> str:
    """The checkout's short revision, with `-dirty` when it has uncommitted changes (read in the repository,
    whatever the working directory)."""
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO)
    return out.stdout.strip() + ("-dirty" if dirty_files() else "")


def dirty_files() -> list[str]:
    """The repository's uncommitted paths (`git status --porcelain`), as `XY path`."""
    out = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True, cwd=REPO)
    return [line for line in out.stdout.splitlines() if line.strip()]


def code_fingerprint(paths: list[str], packages: tuple[str, ...] = ("lerobot", "torch", "ortools")) -> str:
    """A SHA-256 of the Python files under `paths` (relative to the repository; files or folders) and the
    installed versions of `packages`: equal fingerprints, the same code made the result."""
    digest = hashlib.sha256()
    for path in paths:
        root = REPO / path
        for file in sorted(root.rglob("*.py")) if root.is_dir() else [root]:
            digest.update(str(file.relative_to(REPO)).encode() + b"\0" + file.read_bytes() + b"\0")
    for package in packages:
        digest.update(f"{package}=={metadata.version(package)}\0".encode())
    return digest.hexdigest()[:16]
