#!/usr/bin/env bash
# Disk full, for real: a small tmpfs per case (root), a training run or a demo that fills it,
# then what survived. For each size:
#   - the exit code and the error line of the run that hit ENOSPC;
#   - `autotelic-report` on the trace it left (0 whole, 3 cut), and how many episodes verified;
#   - for training: the tmpfs grown (remount), `autotelic train --resume`, and the final
#     checkpoint, metrics and trace compared byte for byte with an uninterrupted run.
# The "filled" cases give the run a roomy tmpfs and fill it with another file once the run's
# first (or second) checkpoint is written, as another job on a shared disk would: the next
# write, a trace flush, finds no space.
#
#   sudo bash reports/faults/disk-full.sh target/release /tmp/disk-full
#
# Prints one Markdown table row per case (reports/faults.md holds a run of it).
set -uo pipefail
BIN="$(cd "${1:?directory with autotelic and autotelic-report}" && pwd)"
WORK="${2:?scratch directory}"
SIZES_KB="${SIZES_KB:-256 1024 3300 3500 5200 6400 6800}"
DEMO_SIZES_KB="${DEMO_SIZES_KB:-16 48 96}"
TRAIN=(train --arch rn --n-blocks 3 --epochs 4 --cycles 2 --updates 2 --eval-goals 1 --workers 1
  --seed 3 --out run --quiet)

rm -rf "$WORK" && mkdir -p "$WORK/whole"
(cd "$WORK/whole" && "$BIN/autotelic" "${TRAIN[@]}" >/dev/null 2>&1) || { echo "uninterrupted run failed"; exit 1; }
sum() { b2sum "$1" 2>/dev/null | cut -c1-16; }

echo "| case | tmpfs | exit | error (first 110 characters) | trace report | verified | after resume |"
echo "| --- | --- | --- | --- | --- | --- | --- |"
for kb in $SIZES_KB fill1 fill2; do
  d="$WORK/train-$kb"
  mkdir -p "$d"
  filler_after="${kb#fill}"
  mount_size="${kb}k"; [ "$filler_after" != "$kb" ] && mount_size=16m
  mount -t tmpfs -o "size=$mount_size" tmpfs "$d" || { echo "mount failed (run as root)"; exit 1; }
  if [ "$filler_after" != "$kb" ]; then
    # A roomy disk, filled by another file after checkpoint number $filler_after.
    (cd "$d" && exec "$BIN/autotelic" "${TRAIN[@]}" >/dev/null 2>"$d.err") &
    pid=$!
    n=0; last=""
    while kill -0 "$pid" 2>/dev/null; do
      # Each checkpoint is a new file (written aside, then renamed): a new inode.
      now="$(stat -c %i "$d/run/checkpoint.safetensors" 2>/dev/null)"
      if [ -n "$now" ] && [ "$now" != "$last" ]; then n=$((n + 1)); last="$now"; fi
      if [ "$n" -ge "$filler_after" ]; then dd if=/dev/zero of="$d/filler" bs=64k 2>/dev/null; break; fi
      sleep 0.001
    done
    wait "$pid"; code=$?
    rm -f "$d/filler"
  else
    (cd "$d" && "$BIN/autotelic" "${TRAIN[@]}" >/dev/null 2>"$d.err")
    code=$?
  fi
  err="$(head -c 110 "$d.err" | tr '\n|' '  ')"
  rep="-"; ver="-"
  if [ -f "$d/run/trace.mcap" ]; then
    out="$("$BIN/autotelic-report" "$d/run/trace.mcap" --out "$WORK/report-$kb" --rerun off 2>/dev/null)"
    rep=$?
    ver="$(grep '^verified' <<<"$out" | sed 's/verified *//; s/ bit-exact.*//')"
  fi
  # Room again: the run resumes (or, without a checkpoint, starts again) and must end with
  # the uninterrupted run's bytes.
  mount -o remount,size=64m "$d"
  if [ -f "$d/run/checkpoint.safetensors" ]; then
    (cd "$d" && "$BIN/autotelic" train --resume run --quiet >/dev/null 2>&1); how="resumed"
  else
    (cd "$d" && "$BIN/autotelic" "${TRAIN[@]}" >/dev/null 2>&1); how="no checkpoint: started again"
  fi
  same="identical"
  for f in trace.mcap checkpoint.safetensors metrics.csv config.toml; do
    [ "$(sum "$d/run/$f")" = "$(sum "$WORK/whole/run/$f")" ] || same="DIFFERENT ($f)"
  done
  [ -e "$d/run/checkpoint.safetensors.tmp" ] && same="$same; .tmp left"
  size="${kb} KiB"; [ "${kb#fill}" != "$kb" ] && size="16 MiB, filled after checkpoint ${kb#fill}"
  echo "| train | $size | $code | $err | $rep | $ver | $how, $same |"
  umount "$d"
done
for kb in $DEMO_SIZES_KB; do
  d="$WORK/demo-$kb"
  mkdir -p "$d"
  mount -t tmpfs -o "size=${kb}k" tmpfs "$d" || exit 1
  (cd "$d" && "$BIN/autotelic" demo --class S2 --episodes 6 --out d.mcap --quiet >/dev/null 2>"$d.err")
  code=$?
  err="$(head -c 110 "$d.err" | tr '\n|' '  ')"
  out="$("$BIN/autotelic-report" "$d/d.mcap" --out "$WORK/report-demo-$kb" --rerun off 2>/dev/null)"
  rep=$?
  ver="$(grep '^verified' <<<"$out" | sed 's/verified *//; s/ bit-exact.*//')"
  echo "| demo | ${kb} KiB | $code | $err | $rep | $ver | - |"
  umount "$d"
done
