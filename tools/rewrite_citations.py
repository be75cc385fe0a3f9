"""Rewrite citations of the original, out-of-repository specification to the project's docs.

The physical spec's sections live on as docs/model.md §1–§16 (same numbers, same
topics) and the service spec's content is described in docs/service.md,
so every citation can be rewritten mechanically:

    spec §N, spec/model.md §N, spec/model.md section N   ->  docs/model.md §N
    spec Eq. N, spec/model.md Eq. N                      ->  docs/model.md §S (it names Eq. N)
    spec/service.md                                      ->  docs/service.md
    ../shared/spec/…, shared/spec/…                      ->  as spec/…, then the above

Idempotent: its output contains none of the patterns it rewrites. Run from anywhere:
``python tools/rewrite_citations.py`` rewrites the repository in place and lists what it
changed; ``--check`` only lists and exits 1 if anything would change.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Python sources whose citations are rewritten (the scan of tests/test_docs.py).
CODE_DIRS = ("esail_ros", "msgs_util", "bench", "tests", "tools")
#: Documentation rewritten too: (path, rewrite service citations). The README's
#: "Changed from spec/service.md" is a remark about the original design, not a citation
#: to follow, and docs/service.md is where the service citations point.
MARKDOWN_FILES = (("README.md", False), ("docs/ARCHITECTURE.md", True),
                  ("docs/analysis.md", True))
#: This file names the patterns it rewrites; the model doc is the target itself.
SKIP = ("tools/rewrite_citations.py", "docs/model.md", "tests/test_docs.py")

MAX_LINE = 100  # ruff's line length (pyproject.toml)

SERVICE_TARGET = 'docs/service.md'

#: Section of docs/model.md that restates each equation of the paper.
EQUATION_SECTION = {
    **{n: 4 for n in range(1, 11)},
    11: 3, 12: 3, 13: 3, 14: 5, 15: 2, 16: 5, 17: 6, 18: 3, 19: 5, 20: 7,
    **{n: 7 for n in range(21, 29)},
    **{n: 8 for n in range(29, 37)},
    37: 11, 38: 11,
}

_SHARED_PREFIX = re.compile(r"(?:/work/|(?:\.\./)+)?shared/spec/")
_SPEC_MODEL = r"\bspec(?:/model\.md)?"


def _equation(match: re.Match) -> str:
    # the section names the paper's equation; the short form keeps lines within 100
    section = EQUATION_SECTION.get(int(match.group("eq")))
    return f"docs/model.md §{section}" if section else "docs/model.md"


#: (pattern, replacement) in order; the whitespace between words is kept, so wrapped
#: lines stay wrapped.
MODEL_RULES: list[tuple[re.Pattern, str | Callable[[re.Match], str]]] = [
    (re.compile(_SPEC_MODEL + r"\s+Eq\.\s*(?P<eq>\d+)"), _equation),
    (re.compile(r"spec/model\.md(\s+)(?:section|§)\s*(\d+)"), r"docs/model.md\1§\2"),
    (re.compile(r"\bspec(\s*)§\s*(\d+)"), r"docs/model.md\1§\2"),
    (re.compile(r"\bthe spec's(\s+)T_b2g"), r"the T_b2g\1of docs/model.md §2"),
    (re.compile(r"\(spec: no damping\)"), "(docs/model.md §1: no damping)"),
    (re.compile(r"spec/model\.md"), "docs/model.md"),
]
#: A second citation of docs/model.md on the same line keeps only its section.
_REPEATED_ON_LINE = re.compile(r"(docs/model\.md §\d+[^\n]*?)docs/model\.md (§\d+)")
SERVICE_RULES: list[tuple[re.Pattern, str | Callable[[re.Match], str]]] = [
    (re.compile(r"\(spec/service\.md\)"), '(docs/service.md)'),
    (re.compile(r"spec/service\.md"), SERVICE_TARGET),
]


def rewrite_text(text: str, service: bool = True) -> str:
    """The text with every citation of the out-of-repository spec rewritten.

    Parameters
    ----------
    text : str
        Source or Markdown text.
    service : bool
        Also rewrite citations of the service spec (not in the README itself, see
        MARKDOWN_FILES).

    Returns
    -------
    str
        The rewritten text; ``rewrite_text(rewrite_text(t)) == rewrite_text(t)``.
    """
    out = _SHARED_PREFIX.sub("spec/", text)
    rules = MODEL_RULES + (SERVICE_RULES if service else [])
    for pattern, replacement in rules:
        out = pattern.sub(replacement, out)
    if out != text:
        out = _shorten_repeats(text, out)
    return out


def _shorten_repeats(old: str, new: str) -> str:
    """Drop the file name of a repeated citation on lines the rewrite changed."""
    old_lines = set(old.splitlines())
    lines = []
    for line in new.splitlines(keepends=True):
        if line.rstrip("\n") not in old_lines:
            previous = None
            while previous != line:
                previous, line = line, _REPEATED_ON_LINE.sub(r"\1\2", line)
        lines.append(line)
    return "".join(lines)


def target_files(repo: Path = REPO) -> Iterable[tuple[Path, bool]]:
    """(path, rewrite service citations too) of every file the rewrite covers."""
    for d in CODE_DIRS:
        for path in sorted((repo / d).rglob("*.py")):
            if path.relative_to(repo).as_posix() not in SKIP:
                yield path, True
    for name, service in MARKDOWN_FILES:
        path = repo / name
        if path.exists():
            yield path, service


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="list, change nothing")
    ap.add_argument("--repo", type=Path, default=REPO)
    args = ap.parse_args(argv)
    changed = []
    for path, service in target_files(args.repo):
        old = path.read_text(encoding="utf-8")
        new = rewrite_text(old, service=service)
        if new != old:
            changed.append(path.relative_to(args.repo).as_posix())
            if not args.check:
                path.write_text(new, encoding="utf-8")
    for name in changed:
        print(("would rewrite " if args.check else "rewrote ") + name)
        text = (args.repo / name).read_text(encoding="utf-8")
        if not args.check and name.endswith(".py"):
            for k, line in enumerate(text.splitlines(), 1):
                if len(line) > MAX_LINE:
                    print(f"  {name}:{k}: {len(line)} characters, re-wrap by hand")
    return 1 if (args.check and changed) else 0


if __name__ == "__main__":
    sys.exit(main())
