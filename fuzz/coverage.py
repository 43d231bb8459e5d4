#!/usr/bin/env python3
"""This project's code edges a fuzz target's corpus reaches, per source file.

libFuzzer's `-print_coverage=1` lists every instrumented function linked into the target
binary with its edges covered / edges in all ("COVERED_FUNC: hits: 3 edges: 5/9 NAME
FILE:LINE", or UNCOVERED_FUNC). This sums them over the functions whose FILE lies in this
repository's `src/`, per file, so a report can say how much of the reader (not of rapier or
serde) the corpus reaches. Code the linker dropped as unreachable from the target is not
counted: the figures are of the code the target can reach at all. An edge counts where its
instructions are: the library code inlined into this project's functions (slice indexing,
iterators, the mcap and prost parsers) and their panic and unwind paths, which a run without a
panic never takes, are in the totals. The last column counts the file's own source lines holding
an edge never taken, in the functions entered (libFuzzer lists no lines for a function never
entered, which counts in the edge columns only); `--lines` lists them.

    B=$CARGO_TARGET_DIR/x86_64-unknown-linux-gnu/release
    $B/trace_reader fuzz/corpus/trace_reader -runs=0 -print_coverage=1 2>&1 \\
        | python3 fuzz/coverage.py
"""
import os
import re
import sys

LINE = re.compile(r"^(UN)?COVERED_FUNC: hits: \d+ edges: (\d+)/(\d+) .* (\S+):\d+$")
PC = re.compile(r"^UNCOVERED_PC: (\S+):(\d+)$")


def own_name(path: str, prefix: str) -> str | None:
    """This repository's name for a source path: `src/...`, or the generated protobuf code
    (prost's output in the build's OUT_DIR, `autotelic.trace.v1.rs`); None for others."""
    if path.startswith(prefix):
        return "src/" + path[len(prefix):]
    if "/out/" in path and os.path.basename(path).startswith("autotelic."):
        return "generated: " + os.path.basename(path)
    return None


def main() -> int:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    prefix = os.path.join(root, "src") + os.sep
    per_file: dict[str, list[int]] = {}
    # Per file, its own lines (in functions entered) holding an edge never taken. A line is
    # credited to the file of the function it sits under and counted only when it is that
    # file's own (not library code inlined there). libFuzzer lists these lines only for
    # functions entered at least once: a function never entered counts in the edge columns.
    open_lines: dict[str, set[int]] = {}
    current: str | None = None
    for raw in sys.stdin:
        text = raw.strip()
        pc = PC.match(text)
        if pc:
            if current is not None and own_name(pc.group(1), prefix) == current and pc.group(2) != "0":
                open_lines.setdefault(current, set()).add(int(pc.group(2)))
            continue
        m = LINE.match(text)
        if not m:
            continue
        current = own_name(m.group(4), prefix)
        if current is None:
            continue
        covered, total = int(m.group(2)), int(m.group(3))
        acc = per_file.setdefault(current, [0, 0, 0, 0])
        acc[0] += covered
        acc[1] += total
        acc[2] += 1 if covered > 0 else 0
        acc[3] += 1
    if not per_file:
        print("coverage.py: no function of this repository's src/ in the input "
              "(run the target with -runs=0 -print_coverage=1)", file=sys.stderr)
        return 1
    print("| file | edges covered | of | share | functions entered | own lines with an edge not taken, in functions entered |")
    print("| --- | --- | --- | --- | --- | --- |")
    sums = [0, 0, 0, 0]
    for name in sorted(per_file):
        c, t, fc, ft = per_file[name]
        sums = [a + b for a, b in zip(sums, per_file[name])]
        share = f"{c / t:.0%}" if t else "-"
        lines = len(open_lines.get(name, ()))
        shown = name if name.startswith("generated") else f"`{name}`"
        print(f"| {shown} | {c:,} | {t:,} | {share} | {fc} of {ft} | {lines} |")
    c, t, fc, ft = sums
    every = sum(len(v) for v in open_lines.values())
    print(f"| all | {c:,} | {t:,} | {c / t:.0%} | {fc} of {ft} | {every} |")
    if "--lines" in sys.argv:
        for name in sorted(open_lines):
            for line in sorted(open_lines[name]):
                print(f"{name}:{line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
