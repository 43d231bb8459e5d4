#!/usr/bin/env bash
# A/B of two binaries on one figure, alternating short runs on one core so that both see the
# same drift of a noisy machine: prints every run, then per binary the median and best, and
# B's median and best over A's.
# Usage (from the repository root):
#   bash reports/bench/ab.sh BIN_A BIN_B METRIC ROUNDS CORE -- ARGS...
#   e.g. bash reports/bench/ab.sh runs/bin/autotelic-OLD target/release/autotelic \
#          sac_updates_per_sec_rn 8 0 -- bench sac --arch rn --seconds 2
# METRIC: the first word of the `name value unit` line to read (higher is better).
set -euo pipefail
a=$1 b=$2 metric=$3 rounds=$4 core=$5
shift 5
[ "${1:-}" = "--" ] && shift
echo "# host: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), loadavg $(cut -d' ' -f1-3 /proc/loadavg)"
echo "# A = $a, B = $b, $metric, $rounds rounds of: $*"
va=() vb=()
for ((i = 1; i <= rounds; i++)); do
  for which in a b; do
    bin=$a
    [ $which = b ] && bin=$b
    v=$(taskset -c "$core" "$bin" "$@" 2>&1 | awk -v m="$metric" '$1 == m { print $2; exit }')
    [ -n "$v" ] || { echo "no $metric line from $bin" >&2; exit 1; }
    echo "$which $v"
    if [ $which = a ]; then va+=("$v"); else vb+=("$v"); fi
  done
done
printf '%s\n' "${va[@]}" > /tmp/ab.$$.a
printf '%s\n' "${vb[@]}" > /tmp/ab.$$.b
python3 - /tmp/ab.$$.a /tmp/ab.$$.b "$metric" <<'PY'
import statistics, sys
a = [float(x) for x in open(sys.argv[1])]
b = [float(x) for x in open(sys.argv[2])]
m = sys.argv[3]
for name, v in (("A", a), ("B", b)):
    print(f"{m} {name}: median {statistics.median(v):.4g}, best {max(v):.4g}, worst {min(v):.4g}")
print(f"{m} B/A: median {statistics.median(b) / statistics.median(a):.3f}, best {max(b) / max(a):.3f}")
PY
rm -f /tmp/ab.$$.a /tmp/ab.$$.b
