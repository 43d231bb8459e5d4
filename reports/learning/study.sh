#!/usr/bin/env bash
# A learning study: every condition of STUDY (a directory holding one config per condition and
# a file `conditions` naming them in order) x seeds, a fixed wall-clock budget of one core per
# run, two runs at a time and nothing else on the machine. Run from the repository root after
# `cargo build --release`:
#
#   bash reports/learning/study.sh STUDY train [OUT [SEED...]]   (default OUT: runs/<study name>, seeds 0 1 2)
#   bash reports/learning/study.sh STUDY verify [OUT]
#   bash reports/learning/study.sh STUDY one OUT CONDITION SEED CORE   (one run, pinned to CORE)
#   autotelic-report compare STUDY/runs/*.json --reference AGENT --out STUDY/comparison
#
# `train` runs the conditions of each SEED, two at a time, each pinned to one core (taskset)
# and stopped by `timeout` after BUDGET_SECS (default 1800) of wall clock. Wall clock, not CPU
# time: with other work on the machine a CPU second buys less training, so the machine must be
# left to the study while it runs. The seeds run one after the other and a seed's pairs never
# mix with another seed's, so that the machine's speed of the hour is shared by the runs of a
# seed (machines here vary 3-4x from day to day). The pairing changes with the seed (seed_order
# below): with four conditions, seeds 0, 1, 2 take the three ways to pair them ({0,1}{2,3},
# {0,2}{1,3}, {3,0}{1,2}) and seeds 3, 4 the first two again with the pairs' order and cores
# swapped, so every condition runs beside every other and in both half-hours; with another
# count, seed s starts at condition 2s mod n and an odd one out runs alone. A run is trained
# when OUT/<condition>-<seed>/done exists (it records the budget, the wall seconds and the
# binary); one cut short (the machine stopped) is started again from nothing, so each trained
# run had its whole budget. With NOT_AFTER set (anything `date -d` reads, read once at the
# start), a pair that could not end by then is not started. Ctrl-C or a TERM stops the runs
# in progress (they are not recorded); a second `train` or `one` into the same OUT is refused.
#
# `verify` re-simulates every trained run's trace with autotelic-report (every episode, bit for
# bit) and records what the comparison needs in the repository, since run directories do not
# outlive the machine: runs/<condition>-<seed>.json (the report's run.json: evaluation tallies,
# the trace's length and BLAKE3, whether every episode verified), runs/<condition>-<seed>-metrics.csv
# (the training's own metrics) and runs/<condition>-<seed>.txt (budget, wall seconds, exit codes,
# the binaries, the verification line). A recorded run is skipped by both commands. A trace that
# does not verify is recorded all the same (its run.json says so, and the comparison exits 3).
#
# BIN and REPORT name the binaries (default: the release build); keep one training binary for
# the runs of a study (copy it under runs/bin/ with its commit in the name). Exit status: 0
# when every run asked for was trained (or verified), 1 when one failed or the deadline
# stopped the study, 2 for a usage error.
# One block, read whole before any of it runs: the file may be edited while a run goes on.
{
set -uo pipefail
cd "$(dirname "$0")/../.." || exit 1
usage="usage: study.sh STUDY train [OUT [SEED...]] | study.sh STUDY verify [OUT] | study.sh STUDY one OUT CONDITION SEED CORE"
study="${1:-}"
if [ -z "$study" ] || [ ! -f "$study/conditions" ]; then
    echo "study.sh: the first argument is a study directory with a 'conditions' file (reports/learning/arch-s3)" >&2
    exit 2
fi
study="${study%/}"
record="$study/runs"
release="${CARGO_TARGET_DIR:-target}/release"
bin="${BIN:-$release/autotelic}"
report="${REPORT:-$release/autotelic-report}"
budget_secs="${BUDGET_SECS:-1800}"
read -r -a conditions < <(grep -v '^#' "$study/conditions" | tr '\n' ' ')
n=${#conditions[@]}
if [ "$n" -eq 0 ]; then
    echo "study.sh: $study/conditions names no condition" >&2
    exit 2
fi
command="${2:-}"
out="${3:-runs/$(basename "$study")}"
shift $(($# < 3 ? $# : 3))
args=("$@")
seeds=("$@")
[ ${#seeds[@]} -eq 0 ] && seeds=(0 1 2)
case "$command" in
train)
    for i in "${!seeds[@]}"; do
        if ! [[ "${seeds[$i]}" =~ ^[0-9]+$ ]]; then
            echo "study.sh: a seed is a non-negative integer, not '${seeds[$i]}'" >&2
            exit 2
        fi
        seeds[$i]=$((10#${seeds[$i]}))
    done ;;
one)
    if [ ${#args[@]} -ne 3 ] || ! [[ "${args[1]}" =~ ^[0-9]+$ && "${args[2]}" =~ ^[0-9]+$ ]]; then
        echo "usage: study.sh STUDY one OUT CONDITION SEED CORE (SEED and CORE integers)" >&2
        exit 2
    fi ;;
verify) ;;
*)
    echo "$usage" >&2
    exit 2 ;;
esac
deadline=""
if [ -n "${NOT_AFTER:-}" ]; then
    deadline=$(date -d "$NOT_AFTER" +%s) || {
        echo "study.sh: NOT_AFTER='$NOT_AFTER' is not a time date reads" >&2
        exit 2
    }
fi
need() {
    if [ ! -x "$1" ]; then
        echo "study.sh: $1 not found; run 'cargo build --release' first (or set CARGO_TARGET_DIR, BIN or REPORT)" >&2
        exit 1
    fi
}
for condition in "${conditions[@]}"; do
    if [ ! -f "$study/$condition.toml" ]; then
        echo "study.sh: $study/conditions names $condition, but $study/$condition.toml does not exist" >&2
        exit 2
    fi
done
mkdir -p "$out" "$record"

# The conditions of a seed in the order they are paired (positions 2k and 2k+1 side by side,
# the first of a pair on core 0).
seed_order() {
    local seed=$1
    if [ "$n" -eq 4 ]; then
        case $((seed % 5)) in
        0) echo 0 1 2 3 ;;
        1) echo 0 2 1 3 ;;
        2) echo 3 0 1 2 ;;
        3) echo 3 2 1 0 ;;
        4) echo 3 1 2 0 ;;
        esac
    else
        local k
        for ((k = 0; k < n; k++)); do echo -n "$(((k + 2 * seed) % n)) "; done
        echo
    fi
}

# One run, in a subshell of its own (started with &). A TERM sent to the script's process group
# must not end the subshell before the script has stopped its timeout (the timeout would run on
# unwatched): the subshell takes TERM as a no-op, which its children do not inherit.
train_one() {
    local condition=$1 seed=$2 core=$3 dir="$out/$1-$2"
    trap ':' TERM
    [ -e "$dir/done" ] && return 0
    rm -rf "$dir"
    local started rc
    started=$(date +%s)
    timeout "$budget_secs" taskset -c "$core" "$bin" train --quiet \
        --config "$study/$condition.toml" --seed "$seed" --out "$dir" \
        > "$out/$condition-$seed.log" 2>&1
    rc=$?
    # 124: stopped by its time budget, the expected end.
    if [ "$rc" -eq 124 ] || [ "$rc" -eq 0 ]; then
        if echo "budget_wall_secs=$budget_secs ran_secs=$(($(date +%s) - started)) train_exit=$rc bin=$(basename "$bin") core=$core" > "$dir/done"; then
            echo "$condition seed $seed: exit $rc"
            return 0
        fi
    fi
    echo "$condition seed $seed: exit $rc (not recorded: see $out/$condition-$seed.log)"
    return 1
}

verify_one() {
    local name=$1 dir="$out/$1"
    [ -e "$record/$name.json" ] && return 0
    # From inside OUT, so that the recorded run.json names the trace as <condition>-<seed>/trace.mcap
    # and not by a path of this machine.
    (cd "$out" && "$report_abs" "$name/trace.mcap" --out "$name/report" --rerun off --quiet --jobs 1) \
        > "$dir/report.log" 2>&1
    local rc=$?
    # 3 is expected: a run stopped by its time budget has no summary section. The run.json is
    # copied last: its presence marks the record complete.
    if [ -e "$dir/report/run.json" ] && { [ "$rc" -eq 0 ] || [ "$rc" -eq 3 ]; }; then
        cp "$dir/metrics.csv" "$record/$name-metrics.csv" &&
            echo "$(cat "$dir/done") report_exit=$rc report=$(basename "$report") $(grep -m1 '^verified' "$dir/report.log" | tr -s ' ')" \
                > "$record/$name.txt" &&
            cp "$dir/report/run.json" "$record/$name.json.tmp" &&
            mv "$record/$name.json.tmp" "$record/$name.json" || return 1
        echo "$name: report exit $rc"
        return 0
    fi
    echo "$name: report exit $rc (not recorded: see $dir/report.log)"
    return 1
}

# Whether a pair started now would end by the deadline (always, without one).
time_left_for_a_pair() {
    [ -z "$deadline" ] && return 0
    [ $(($(date +%s) + budget_secs + 60)) -le "$deadline" ]
}

# Training holds OUT/.lock: a second study.sh training into OUT is refused.
hold_lock() {
    exec 9> "$out/.lock"
    if ! flock -n 9; then
        echo "study.sh: another study.sh is training into $out" >&2
        exit 1
    fi
}

# Ctrl-C or a TERM: stop the runs in progress. Each `timeout` is in a process group of its own
# and the subshell running it ignores Ctrl-C, so the signal goes to each subshell's child (the
# timeout, which passes it to the training); the run then ends with 143, not recorded.
running=()
stop_runs() {
    trap - INT TERM
    for pid in "${running[@]}"; do pkill -TERM -P "$pid" 2>/dev/null; done
    wait
    echo "study.sh: stopped; the runs in progress were not recorded" >&2
    exit 1
}

status=0
case "$command" in
train)
    need "$bin"
    hold_lock
    trap stop_runs INT TERM
    for seed in "${seeds[@]}"; do
        read -r -a order < <(seed_order "$seed")
        for ((k = 0; k < ${#order[@]}; k += 2)); do
            pair=("${conditions[${order[$k]}]}")
            [ $((k + 1)) -lt ${#order[@]} ] && pair+=("${conditions[${order[$((k + 1))]}]}")
            pending=()
            for condition in "${pair[@]}"; do
                [ -e "$record/$condition-$seed.json" ] || [ -e "$out/$condition-$seed/done" ] ||
                    pending+=("$condition")
            done
            [ ${#pending[@]} -eq 0 ] && continue
            if ! time_left_for_a_pair; then
                echo "study.sh: not starting ${pending[*]} of seed $seed and what follows: it would not end by $NOT_AFTER" >&2
                exit 1
            fi
            running=()
            core=0
            for condition in "${pending[@]}"; do
                train_one "$condition" "$seed" "$core" &
                running+=($!)
                core=$((core + 1))
            done
            for pid in "${running[@]}"; do wait "$pid" || status=1; done
            running=()
        done
    done
    ;;
one)
    need "$bin"
    hold_lock
    trap stop_runs INT TERM
    train_one "${args[@]}" &
    running=($!)
    wait "${running[0]}" || status=1
    ;;
verify)
    need "$report"
    report_abs="$(realpath "$report")"
    for done in "$out"/*/done; do
        [ -e "$done" ] || continue
        verify_one "$(basename "$(dirname "$done")")" || status=1
    done
    ;;
esac
exit $status
}
