"""Where an artifact came from: the code version that made it."""

from __future__ import annotations

import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path


@lru_cache(maxsize=1)
def code_version() -> dict:
    """Package version, and the git commit (and whether the tree had changes) when run from a checkout."""
    try:
        version = metadata.version("vt")
    except metadata.PackageNotFoundError:
        version = "unknown"
    repo = Path(__file__).resolve().parents[1]
    commit, dirty = None, None
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip() or None
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                                capture_output=True, text=True, timeout=10, check=True).stdout
        dirty = bool(status.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return {"package": version, "git_commit": commit, "git_dirty": dirty}


REPOSITORY = Path(__file__).resolve().parents[1]
OUTSIDE = "<outside the repository>"


def portable_path(path, *, within=None, within_label: str | None = None) -> str:
    """How a record (results, evaluations) names a path so that it reads the same on any machine: relative to
    `within` (written as within_label/...), else relative to the repository, else "$VT_HOME/..." inside vt's
    store, else "<outside the repository>/NAME" (a folder of the machine that wrote the record: only its name
    is kept, never where it was)."""
    import os

    p = Path(os.path.abspath(Path(path).expanduser()))
    candidates = []
    if within is not None:
        candidates.append((Path(os.path.abspath(Path(within).expanduser())), within_label))
    candidates.append((REPOSITORY, None))
    home = os.environ.get("VT_HOME") or str(Path.home() / ".cache" / "vt")
    candidates.append((Path(os.path.abspath(home)), "$VT_HOME"))
    for base, label in candidates:
        try:
            rel = p.relative_to(base).as_posix()
        except ValueError:
            continue
        return rel if label is None else (label if rel == "." else f"{label}/{rel}")
    return f"{OUTSIDE}/{p.name}"


def portable_reference(value) -> str:
    """A dataset or model as a record names it: a reference (NAME@VERSION, hf:OWNER/NAME@REVISION) as it is,
    a directory through portable_path."""
    import os

    text = str(value)
    if "@" in text and not os.path.exists(text):
        return text
    return portable_path(text)


class DirtyCodeError(ValueError):
    """A record meant for the repository's results/ would come from code that is not committed."""


def require_committed(what: str, versions: dict[str, dict]) -> None:
    """Raise DirtyCodeError unless every code version (name -> code_version()-style dict) names a git commit
    with no uncommitted changes: results committed to the repository come from committed code."""
    bad = [f"{name} (git {str(v.get('git_commit') or 'none')[:12]}"
           f"{', uncommitted changes' if v.get('git_dirty') else ''})"
           for name, v in versions.items() if not v.get("git_commit") or v.get("git_dirty") is not False]
    if bad:
        raise DirtyCodeError(f"{what} would come from code that is not committed: {'; '.join(bad)}. Commit the "
                             f"code and rerun (results in the repository must name a commit that made them), or "
                             f"write the output outside the repository's results/")
