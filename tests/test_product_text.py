"""The product text speaks in the present tense.

README, docs, code, tests, benchmarks, workflows, campaigns and the Makefile say what
holds and why, not when or in which working session it came about: no session
numbers, no pointers into a development diary by item number, no issue numbers, no
phrases that date a default. The design record lives in docs/design-notes.md, by
topic; comments cite its sections by name. (The examples below are split across
string literals so that this file does not match its own patterns.)
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the product text: files and directories, relative to the repository root
PRODUCT_PATHS = ["README.md", "Makefile", "docs", "sphmpi", "tests", "benchmarks",
                 "workflows", "campaigns"]

#: file suffixes read as text (binary files such as figures and numba caches are skipped)
TEXT_SUFFIXES = {".md", ".py", ".toml", ".txt", ".cfg", ".ini", ".yaml", ".yml", ".sh",
                 ".smk", ""}

#: history words, case-insensitive
HISTORY_PATTERNS = [
    re.compile(r"\bsessions?\b", re.IGNORECASE),
    re.compile(r"(?<![-\w])NOTES\.md\b", re.IGNORECASE),
    re.compile(r"\bNOTES\s+(item\s+)?\d", re.IGNORECASE),
    re.compile(r"\bissues?\s+\d", re.IGNORECASE),
    re.compile(r"\bthe\s+default\s+until\b", re.IGNORECASE),
    re.compile(r"\bas\s+before\b", re.IGNORECASE),
    re.compile(r"\bthe\s+old\s+default\b", re.IGNORECASE),
]

#: legitimate uses of "session": a POSIX process session (setsid, start_new_session)
#: and pytest's test session are not working sessions
ALLOWED = re.compile(r"start_new_session|setsid|new (process )?session|pytest session|"
                     r"test session", re.IGNORECASE)

#: this file names the patterns it looks for
SELF = Path(__file__).resolve()


def product_files() -> list[Path]:
    """Every text file of the product, sorted."""
    files: list[Path] = []
    for name in PRODUCT_PATHS:
        path = ROOT / name
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files.extend(p for p in path.rglob("*")
                         if p.is_file() and p.suffix in TEXT_SUFFIXES
                         and "__pycache__" not in p.parts and ".pytest_cache" not in p.parts)
    return sorted(f for f in files if f.resolve() != SELF)


def history_hits(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line of ``text`` holding a history word."""
    hits = []
    for number, line in enumerate(text.splitlines(), start=1):
        cleaned = ALLOWED.sub("", line)
        if any(p.search(cleaned) for p in HISTORY_PATTERNS):
            hits.append((number, line.strip()))
    return hits


def test_the_patterns_catch_history_and_spare_process_sessions() -> None:
    assert history_hits("CFL 0.5 until session" " 12")
    assert history_hits("measured in sessions" " 4-5")
    assert history_hits("see benchmarks/NOTES.md" " 19")
    assert history_hits("(NOTES" " 29)")
    assert history_hits("asked for by issue" " 6")
    assert history_hits("the predictor, the default" " until then")
    assert history_hits("runs the same code as" " before")
    assert history_hits("at its canonical value (the old" " default)")
    assert not history_hits("subprocess.Popen(cmd, start_new_session=True)")
    assert not history_hits("starts every case in a new session (setsid)")
    assert not history_hits("this test session has imported scipy.linalg")
    assert not history_hits("see docs/design-notes.md, 'Neighbour lists and skin'")


def test_product_text_has_no_history_words() -> None:
    found = []
    for path in product_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in history_hits(text):
            found.append(f"{path.relative_to(ROOT)}:{number}: {line[:120]}")
    assert not found, "history words in the product text:\n" + "\n".join(found)
