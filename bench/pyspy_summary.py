"""Summary of a ``py-spy record --format raw --threads`` file (bench_ros.py --py-spy).

    python bench/pyspy_summary.py FILE [--top 30] [--within FUNCTION] [--per-tick N]

Per thread: its samples, then the functions with the most samples inclusive (a function
counted once per stack) and self (the innermost frame), file and function without line
numbers. ``--within F``: only the stacks through a function whose name contains F (the
tick's path, not the start-up). ``--per-tick N --rate R``: the samples as us per tick of a
run of N ticks sampled at R Hz (an estimate: py-spy samples active Python threads only).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

_LINE = re.compile(r"^(?P<stack>.*) (?P<count>\d+)$")
_FRAME = re.compile(r"^(?P<fn>.*?) \((?P<file>[^():]*)(?::\d+)?\)$")


def _frame(text: str) -> str:
    m = _FRAME.match(text.strip())
    if m is None:
        return text.strip()
    return f"{m['fn']} ({Path(m['file']).name})"


def read(path: Path) -> dict[str, list[tuple[list[str], int]]]:
    """Stacks (outermost first) and their counts, per thread label."""
    out: dict[str, list[tuple[list[str], int]]] = defaultdict(list)
    for line in path.read_text().splitlines():
        m = _LINE.match(line)
        if m is None:
            continue
        frames = m["stack"].split(";")
        thread = "?"
        if frames and (frames[0].startswith("thread ") or frames[0].startswith("process ")):
            thread = frames.pop(0)
            if frames and frames[0].startswith("thread "):
                thread = frames.pop(0)
        out[thread].append(([_frame(f) for f in frames], int(m["count"])))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", type=Path)
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--within", default=None)
    ap.add_argument("--per-tick", type=int, default=0, metavar="N")
    ap.add_argument("--rate", type=float, default=250.0)
    args = ap.parse_args(argv)
    scale = (1e6 / args.rate / args.per_tick) if args.per_tick else None
    for thread, stacks in read(args.file).items():
        if args.within:
            stacks = [(s, c) for s, c in stacks if any(args.within in f for f in s)]
        total = sum(c for _, c in stacks)
        if not total:
            continue
        incl: Counter = Counter()
        own: Counter = Counter()
        for frames, count in stacks:
            for f in set(frames):
                incl[f] += count
            if frames:
                own[frames[-1]] += count
        unit = (lambda c: f"{c * scale:8.1f} us") if scale else (lambda c: f"{c:8d}")
        print(f"== {thread}: {total} samples" + (f" = {total * scale:.0f} us/tick"
                                                 if scale else ""))
        for title, counter in (("inclusive", incl), ("self", own)):
            print(f"  -- {title}")
            for f, c in counter.most_common(args.top):
                print(f"  {unit(c)} {100 * c / total:5.1f}%  {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
