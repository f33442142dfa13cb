"""Provenance: which sphmpi source wrote an output (SWIFT-style, into every file)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["git_commit"]


def git_commit() -> str:
    """The commit of the sphmpi source tree, read from ``.git`` (no git process).

    Returns
    -------
    str
        40 hex digits, or ``"unknown"`` (not a git checkout, e.g. a wheel).
    """
    root = Path(__file__).resolve().parents[2]
    git = root / ".git"
    try:
        if git.is_file():  # worktree or submodule: "gitdir: <path>"
            target = git.read_text().strip().removeprefix("gitdir:").strip()
            git = (root / target).resolve()
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head
        ref = head.removeprefix("ref:").strip()
        bases = [git]
        if (git / "commondir").is_file():  # a worktree: refs live in the common dir
            bases.append((git / (git / "commondir").read_text().strip()).resolve())
        for base in bases:
            loose = base / ref
            if loose.is_file():
                return loose.read_text().strip()
            packed = base / "packed-refs"
            if packed.is_file():
                for line in packed.read_text().splitlines():
                    if line.endswith(" " + ref):
                        return line.split()[0]
    except OSError:
        pass
    return "unknown"
