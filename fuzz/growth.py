#!/usr/bin/env python3
"""How a fuzz run's coverage grew: libFuzzer's `cov` and `ft` at every tenth of its run.

libFuzzer prints a status line (`#N NEW cov: C ft: F ... exec/s: R ...`) at each new input and
at each power-of-two execution count. This reads a run's log and prints, for each tenth of
the executions, the coverage reached by then and the wall time (executions / exec/s), so a
plateau (coverage no longer growing) can be read off. One run per log (libFuzzer's `-fork`
mode prints other lines); the minutes come from libFuzzer's whole-number exec/s, so a slow
target's read a little high.

    python3 fuzz/growth.py fuzz/logs/trace_reader.log
"""
import re
import sys

STATUS = re.compile(r"^#(\d+)\s+\w+\s+cov: (\d+) ft: (\d+) .*?exec/s: (\d+)")


def main() -> int:
    if len(sys.argv) != 2:
        print("usage: growth.py LIBFUZZER_LOG", file=sys.stderr)
        return 2
    points = []
    with open(sys.argv[1], errors="replace") as f:
        for number, line in enumerate(f, 1):
            m = STATUS.match(line)
            if m:
                point = tuple(int(g) for g in m.groups())
                if points and point[0] < points[-1][0]:
                    print(f"growth.py: {sys.argv[1]} holds more than one run (the executions "
                          f"start again at line {number}); give it one run's log",
                          file=sys.stderr)
                    return 1
                points.append(point)
    if not points:
        print(f"growth.py: no libFuzzer status line in {sys.argv[1]}", file=sys.stderr)
        return 1
    total = points[-1][0]
    print("| executions | about | cov | ft |")
    print("| --- | --- | --- | --- |")
    k = 0
    for tenth in range(1, 11):
        goal = total * tenth // 10
        while k + 1 < len(points) and points[k + 1][0] <= goal:
            k += 1
        n, cov, ft, rate = points[k]
        minutes = n / rate / 60 if rate else 0.0
        print(f"| {n:,} | {minutes:.0f} min | {cov:,} | {ft:,} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
