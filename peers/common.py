"""What the peer programs share: one `name value unit` line per figure (the median of the runs),
with a `#` line of the runs and their spread, as the bench scripts in reports/bench/ read them."""

import statistics
import sys


def report(name, runs, unit):
    med = statistics.median(runs)
    print(f"{name} {med:.1f} {unit}")
    print(f"#   {name}: runs={[round(r, 1) for r in runs]} min={min(runs):.1f} "
          f"max={max(runs):.1f} spread={(max(runs) - min(runs)) / med * 100:.1f}%")
    sys.stdout.flush()
