#!/usr/bin/env python3
"""Per-window means of a training run's metrics.csv, as a markdown table.

    python3 reports/learning/windows.py METRICS_CSV WINDOW_EPOCHS [COLUMN ...]

Each row is a window of WINDOW_EPOCHS epochs (0-9, 10-19, ... for 10), the last one cut at the
run's last epoch. A column is averaged over the window's epochs that have a value in it:
success columns over the evaluated epochs only (a run evaluating every second epoch leaves the
others empty), the training's columns (`lifted_share`, `stacked_share`, ...) over every epoch.
Without COLUMNs: `global_success_rate` and every class column (the ones between it and
`critic_loss`). An epoch written twice (trained again after a resume) counts once, the later
row. Uses only the standard library.
"""

import csv
import sys


def main(argv):
    if len(argv) < 3:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    path, window = argv[1], argv[2]
    try:
        window = int(window)
        if window <= 0:
            raise ValueError
    except ValueError:
        print(f"windows.py: WINDOW_EPOCHS is a positive integer, not '{argv[2]}'", file=sys.stderr)
        return 2
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        print(f"windows.py: {path}: {e.strerror}", file=sys.stderr)
        return 1
    if not rows or rows[0][:1] != ["epoch"]:
        print(f"windows.py: {path}: not a metrics.csv (its first column is not 'epoch')", file=sys.stderr)
        return 1
    header = rows[0]
    if len(argv) > 3:
        columns = argv[3:]
    else:
        try:
            first, last = header.index("global_success_rate"), header.index("critic_loss")
        except ValueError:
            print(f"windows.py: {path}: no global_success_rate or critic_loss column", file=sys.stderr)
            return 1
        columns = header[first:last]
    missing = [c for c in columns if c not in header]
    if missing:
        print(f"windows.py: {path}: no column {', '.join(missing)}; it has {', '.join(header)}", file=sys.stderr)
        return 1
    by_epoch = {}
    for n, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            by_epoch[int(row[0])] = row
        except ValueError:
            print(f"windows.py: {path}: line {n}: epoch '{row[0]}' is not an integer", file=sys.stderr)
            return 1
    if not by_epoch:
        print(f"windows.py: {path}: no epochs", file=sys.stderr)
        return 1
    last_epoch = max(by_epoch)
    index = [header.index(c) for c in columns]
    print("| epochs | " + " | ".join(columns) + " |")
    print("| --- |" + " --- |" * len(columns))
    for start in range(0, last_epoch + 1, window):
        end = min(start + window - 1, last_epoch)
        cells = []
        for i in index:
            values = [
                float(by_epoch[e][i])
                for e in range(start, end + 1)
                if e in by_epoch and i < len(by_epoch[e]) and by_epoch[e][i] != ""
            ]
            cells.append(f"{sum(values) / len(values):.3f}" if values else "-")
        print(f"| {start}-{end} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
