#!/usr/bin/env bash
# A long training run in sittings: one run trained to a total wall-clock budget across several
# sittings (machine sessions), each resumed from the run's last checkpoint, with a ledger of
# the wall clock each sitting spent. Run from the repository root after `cargo build --release`:
#
#   bash reports/learning/sittings.sh RUN CONFIG SEED BUDGET_SECS [UNTIL]
#
# The first sitting starts RUN (`autotelic train --config CONFIG --seed SEED --out RUN`); every
# later one resumes it (`autotelic train --resume RUN`), so the run has the same bytes as one
# never stopped. A sitting runs under `timeout` for what is left of BUDGET_SECS, or until UNTIL
# (anything `date -d` reads, read once at the start; a bare time is today's, and one already
# past is refused) when that comes first. CONFIG and SEED only
# matter to the first sitting; a run stopped before its first checkpoint starts again from
# nothing (its wall clock still counts).
#
# The ledger, RUN/sittings.csv, has a row per sitting: its start and end (UTC), the wall seconds
# it spent, the last epoch in RUN/metrics.csv when it ended, how it ended, and the binary. A
# sitting's epochs run from the checkpoint it resumed (the epochs after that checkpoint, lost at
# the previous stop, are trained again) to its last epoch. The wall clock spent is the sum of the
# rows, the lost epochs included. While a sitting runs, RUN/sitting.alive holds the time of its
# last heartbeat (every 30 s); a sitting that ends with the machine, leaving no row, is closed by
# the next one at that heartbeat (`end` = stopped), so the ledger loses at most 30 s of it.
#
# BIN names the training binary (default: the release build); keep one binary for a run's
# sittings (copy it with its commit in the name). MIN_SITTING_SECS (default 600) is the shortest
# sitting worth starting: one shorter may end before its first checkpoint. Exit status: 0 when
# the sitting ended by its budget or UNTIL, or the budget was already spent, or the run trained
# all its epochs; 1 when the training failed, was interrupted (Ctrl-C, TERM, a hangup) or
# another sittings.sh holds RUN; 2 for a usage error.
# One block, read whole before any of it runs: the file may be edited while a run goes on.
{
set -uo pipefail
cd "$(dirname "$0")/../.." || exit 1
usage="usage: sittings.sh RUN CONFIG SEED BUDGET_SECS [UNTIL]"
if [ $# -lt 4 ] || [ $# -gt 5 ]; then
    echo "$usage" >&2
    exit 2
fi
run="${1%/}" config="$2" seed="$3" budget_secs="$4" until="${5:-}"
if ! [[ "$seed" =~ ^[0-9]+$ && "$budget_secs" =~ ^[0-9]+$ ]]; then
    echo "sittings.sh: SEED and BUDGET_SECS are non-negative integers, not '$seed' and '$budget_secs'" >&2
    exit 2
fi
min_secs="${MIN_SITTING_SECS:-600}"
if ! [[ "$min_secs" =~ ^[0-9]+$ ]]; then
    echo "sittings.sh: MIN_SITTING_SECS is a non-negative integer, not '$min_secs'" >&2
    exit 2
fi
deadline=""
if [ -n "$until" ]; then
    deadline=$(date -d "$until" +%s) || {
        echo "sittings.sh: UNTIL='$until' is not a time date reads" >&2
        exit 2
    }
    if [ "$deadline" -le "$(date +%s)" ]; then
        echo "sittings.sh: UNTIL='$until' is $(date -u -d "@$deadline" +%FT%TZ), already past (date reads a bare time as today's: give the date, as in '2026-12-22 01:30')" >&2
        exit 2
    fi
fi
release="${CARGO_TARGET_DIR:-target}/release"
bin="${BIN:-$release/autotelic}"
if [ ! -x "$bin" ]; then
    echo "sittings.sh: $bin not found; run 'cargo build --release' first (or set CARGO_TARGET_DIR or BIN)" >&2
    exit 1
fi
mkdir -p "$run" || exit 1
exec 9> "$run/.sittings.lock"
if ! flock -n 9; then
    echo "sittings.sh: another sittings.sh is training $run" >&2
    exit 1
fi
ledger="$run/sittings.csv"
alive="$run/sitting.alive"
header="sitting,start_utc,end_utc,wall_secs,last_epoch,end,bin"
[ -e "$ledger" ] || echo "$header" > "$ledger"
if [ "$(head -n1 "$ledger")" != "$header" ]; then
    echo "sittings.sh: $ledger does not start with the header '$header'" >&2
    exit 1
fi

iso() { date -u -d "@$1" +%FT%TZ; }
last_epoch() {
    if [ -e "$run/metrics.csv" ]; then
        tail -n1 "$run/metrics.csv" | cut -d, -f1 | grep -E '^[0-9]+$' || echo -
    else
        echo -
    fi
}
rows() { tail -n +2 "$ledger" | grep -c . ; }
spent() { tail -n +2 "$ledger" | awk -F, '{ s += $4 } END { print s + 0 }'; }

# A sitting the machine stopped: its start is in the alive file's first line, its last
# heartbeat in the second (a sitting whose row was written before it stopped is not closed
# twice).
if [ -e "$alive" ]; then
    { read -r started; read -r beat; read -r beat_bin; } < "$alive"
    if [[ "$started" =~ ^[0-9]+$ && "$beat" =~ ^[0-9]+$ ]] &&
        ! tail -n +2 "$ledger" | cut -d, -f2 | grep -qx "$(iso "$started")"; then
        echo "$(($(rows) + 1)),$(iso "$started"),$(iso "$beat"),$((beat - started)),$(last_epoch),stopped,$beat_bin" >> "$ledger"
        echo "sittings.sh: closed the stopped sitting $(rows) at its last heartbeat, $(iso "$beat")"
    fi
    rm -f "$alive"
fi

if [ "$(tail -n +2 "$ledger" | tail -n1 | cut -d, -f6)" = done ]; then
    echo "sittings.sh: $run has trained all its epochs ($(spent) s in $(rows) sittings)"
    exit 0
fi
left=$((budget_secs - $(spent)))
if [ "$left" -le 0 ]; then
    echo "sittings.sh: $run has spent its budget: $(spent) of $budget_secs s in $(rows) sittings"
    exit 0
fi
secs=$left
end_kind=budget
if [ -n "$deadline" ] && [ $((deadline - $(date +%s))) -lt "$secs" ]; then
    secs=$((deadline - $(date +%s)))
    end_kind=until
fi
if [ "$secs" -lt "$min_secs" ]; then
    echo "sittings.sh: not starting a sitting of $secs s (under MIN_SITTING_SECS = $min_secs)"
    exit 0
fi

if [ -e "$run/checkpoint.safetensors" ]; then
    train=("$bin" train --quiet --resume "$run")
else
    train=("$bin" train --quiet --config "$config" --seed "$seed" --out "$run")
fi
started=$(date +%s)
n=$(($(rows) + 1))
echo "sittings.sh: sitting $n of $run from $(iso "$started"), up to $secs s ($(spent) of $budget_secs s spent before it)"
# Ctrl-C, a TERM or a hangup ends the training and closes the sitting's row (`timeout` runs in
# a process group of its own: the signal is passed on).
train_pid=
trap '[ -n "$train_pid" ] && kill -TERM "$train_pid" 2>/dev/null' INT TERM HUP
timeout "$secs" "${train[@]}" > "$run/sitting-$n.log" 2>&1 &
train_pid=$!
# The heartbeat beats while the training runs (if this script is killed, the training goes on
# to its timeout and the heartbeat with it); it and the training hold the lock while they run
# (its sleep does not: a sleep left over would hold it after the end).
heartbeat() {
    while kill -0 "$train_pid" 2>/dev/null; do
        printf '%s\n%s\n%s\n' "$started" "$(date +%s)" "$(basename "$bin")" > "$alive.tmp" && mv "$alive.tmp" "$alive"
        sleep 30 9>&-
    done
}
heartbeat &
beat_pid=$!
# A signal interrupts a wait: wait again until the training has ended.
wait "$train_pid"
rc=$?
while kill -0 "$train_pid" 2>/dev/null; do
    wait "$train_pid"
    rc=$?
done
trap : INT TERM HUP
ended=$(date +%s)
kill "$beat_pid" 2>/dev/null
wait "$beat_pid" 2>/dev/null
status=0
case "$rc" in
124) ;;
0) end_kind=done ;;
130 | 143)
    end_kind=interrupted
    status=1 ;;
*)
    end_kind="failed (exit $rc)"
    status=1 ;;
esac
echo "$n,$(iso "$started"),$(iso "$ended"),$((ended - started)),$(last_epoch),$end_kind,$(basename "$bin")" >> "$ledger"
rm -f "$alive" "$alive.tmp"
echo "sittings.sh: sitting $n ended ($end_kind) at $(iso "$ended"), epoch $(last_epoch); $(spent) of $budget_secs s spent in $(rows) sittings"
[ "$status" -ne 0 ] && echo "sittings.sh: see $run/sitting-$n.log" >&2
exit $status
}
