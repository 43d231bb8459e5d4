#!/usr/bin/env python3
"""Kill storm: SIGKILL a training run at N random moments, resume it each time, and check that
its final checkpoint, metrics and trace are byte-identical to a run never killed.

    python3 reports/faults/kill-storm.py --bin target/release/autotelic --kills 20 --work /tmp/storm

Each kill lands at a random moment of the process's life (a delay drawn from a seeded
generator, up to three epochs' time), or, for every fourth and fifth kill, at a chosen kind of
moment: while a checkpoint is being written (`checkpoint.safetensors.tmp` exists) or while the
trace writer syncs an episode's end (the main thread in fdatasync, read from
/proc/PID/syscall; Linux). Before the kill the process is stopped (SIGSTOP) and, with --classify, its
threads' stacks are read with gdb, so the log says what it was doing: rollout, update,
checkpoint write, trace write, resume (copying the trace back), or start-up. After a kill the
run resumes from its checkpoint (`autotelic train --resume run`), or starts again with the
same command when it had none yet. Both runs use the directory name `run` (in two parent
directories), so even the recorded command lines match and whole files can be compared.

Exit status 0 when every file matches; 1 otherwise. Needs only Python 3 (and gdb for
--classify).
"""

import argparse
import hashlib
import os
import random
import re
import signal
import subprocess
import sys
import time

FILES = ["trace.mcap", "checkpoint.safetensors", "metrics.csv", "config.toml"]


def train_args(args):
    a = ["train", "--arch", args.arch, "--n-blocks", "3", "--epochs", str(args.epochs),
         "--cycles", str(args.cycles), "--updates", str(args.updates), "--eval-goals", "1",
         "--workers", "1", "--seed", str(args.seed), "--out", "run", "--quiet"]
    return a


def digest(path):
    with open(path, "rb") as f:
        return hashlib.blake2b(f.read(), digest_size=16).hexdigest()


def classify(pid, run_dir):
    """What the stopped process `pid` is doing, from its files and (gdb) its stacks."""
    if os.path.exists(os.path.join(run_dir, "checkpoint.safetensors.tmp")):
        files = "checkpoint .tmp present"
    elif os.path.exists(os.path.join(run_dir, "trace.mcap.resume")):
        files = "trace.mcap.resume present"
    else:
        files = ""
    try:
        out = subprocess.run(["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt 60"],
                             capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.TimeoutExpired):
        return "no stack (gdb failed)", files
    # Per thread, its frames innermost first: (function without generic arguments, source
    # file). gdb names this crate's functions without their module, with the file beside.
    threads, frames = [], None
    for line in out.splitlines():
        if line.startswith("Thread "):
            frames = []
            threads.append(frames)
        elif line.startswith("#") and frames is not None:
            m = re.match(r"#\d+\s+(?:0x[0-9a-f]+ in )?(.+?) \(.*\) at (\S+):\d+", line)
            if m:
                frames.append((strip_generics(m.group(1)), m.group(2)))
    def activity(frames):
        ours = [(f, path) for f, path in frames if path.startswith("src/")]
        if not ours:
            return None
        names = [f for f, _ in ours]
        if any(f == "save" and path.endswith("train/checkpoint.rs") for f, path in ours):
            return "checkpoint write"
        # Resuming until its epochs begin (`run_epochs`, which a resumed run's stack holds
        # from then on).
        if "run_epochs" not in names and any(f.startswith("resume") for f in names):
            return "resume (checkpoint read, trace copy)"
        if ours[0][1].startswith("src/trace/writer.rs"):
            return "trace write"
        if any(f == "update" and path.endswith("agent/sac.rs") for f, path in ours) or any(
                "gradient" in f for f, _ in ours):
            return "update"
        if any("eval" in f for f, path in ours if path.endswith("train/run.rs")):
            return "evaluation rollout"
        if any(f in ("rollout", "run_episode_in", "collect") for f, _ in ours):
            return "rollout"
        if any(f in ("with_collective", "new") and path.endswith("train/run.rs") for f, path in ours):
            return "start-up"
        return "other (" + ours[0][0] + " in " + ours[0][1] + ")"
    order = ["checkpoint write", "resume (checkpoint read, trace copy)", "trace write",
             "update", "evaluation rollout", "rollout", "start-up"]
    found = [a for a in (activity(t) for t in threads) if a]
    for a in order:
        if a in found:
            return a, files
    return (found[0] if found else "no frame of this crate"), files


def strip_generics(name):
    out, depth = [], 0
    for c in name:
        if c == "<":
            depth += 1
        elif c == ">":
            depth = max(0, depth - 1)
        elif depth == 0:
            out.append(c)
    return "".join(out)


def run_whole(args, base):
    os.makedirs(base, exist_ok=True)
    t0 = time.monotonic()
    subprocess.run([args.bin] + train_args(args), cwd=base, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.monotonic() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", required=True, help="the autotelic binary")
    p.add_argument("--work", required=True, help="scratch directory (emptied)")
    p.add_argument("--kills", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="run seed and kill-moment seed")
    p.add_argument("--arch", default="rn")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--cycles", type=int, default=4)
    p.add_argument("--updates", type=int, default=8)
    p.add_argument("--classify", action="store_true", help="read each stopped process's stacks with gdb")
    args = p.parse_args()
    subprocess.run(["rm", "-rf", args.work], check=True)
    whole_dir = os.path.join(args.work, "whole")
    storm_dir = os.path.join(args.work, "storm")
    whole_secs = run_whole(args, whole_dir)
    print(f"uninterrupted run: {whole_secs:.1f} s", flush=True)
    os.makedirs(storm_dir)
    run_dir = os.path.join(storm_dir, "run")
    rng = random.Random(args.seed)
    kills = []
    starts = 0
    while True:
        resuming = os.path.exists(os.path.join(run_dir, "checkpoint.safetensors"))
        cmd = [args.bin] + (["train", "--resume", "run", "--quiet"] if resuming else train_args(args))
        proc = subprocess.Popen(cmd, cwd=storm_dir, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        starts += 1
        if len(kills) >= args.kills:
            err = proc.communicate()[1]
            if proc.returncode != 0:
                print(f"final run failed ({proc.returncode}): {err.decode()}")
                return 1
            break
        k = len(kills) + 1
        mode = "checkpoint" if k % 5 == 4 else "trace-sync" if k % 5 == 0 else "random"
        # Up to three epochs' time: on average a process outlives the epoch it redoes, so
        # the storm moves through the run rather than killing its first epoch over and over.
        epoch_secs = whole_secs / args.epochs
        delay = rng.uniform(0.05, 3 * epoch_secs)
        t0 = time.monotonic()
        trace = os.path.join(run_dir, "trace.mcap")
        hit = False
        while proc.poll() is None:
            now = time.monotonic() - t0
            if mode == "random" and now >= delay:
                hit = True
            elif mode == "checkpoint" and os.path.exists(os.path.join(run_dir, "checkpoint.safetensors.tmp")):
                hit = True
            elif mode == "trace-sync" and now >= delay:
                # The main thread inside fdatasync(2) (syscall 75): the trace writer syncing
                # an episode's end (checkpoints use fsync, 74).
                try:
                    with open(f"/proc/{proc.pid}/syscall") as f:
                        hit = f.read().split(" ", 1)[0] == "75"
                except OSError:
                    pass
            if not hit and now > 30:
                hit = True
                mode += " (timed out waiting)"
            if hit:
                break
            time.sleep(0.0005)
        if not hit or proc.poll() is not None:
            # It finished before the moment came: the storm goes on with another run only
            # when epochs are left, so count this as a completed run.
            if proc.returncode != 0:
                print(f"run exited {proc.returncode}: {proc.stderr.read().decode()}")
                return 1
            print(f"kill {k}: the run finished first; the storm ends with {len(kills)} kills")
            break
        os.kill(proc.pid, signal.SIGSTOP)
        at = time.monotonic() - t0
        what, files = classify(proc.pid, run_dir) if args.classify else ("-", "")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        epochs = 0
        metrics = os.path.join(run_dir, "metrics.csv")
        if os.path.exists(metrics):
            with open(metrics) as f:
                epochs = max(0, len(f.read().splitlines()) - 1)
        kills.append((k, mode, at, what, files, resuming, epochs))
        print(f"kill {k:2}: {mode:12} at {at:6.3f} s of a {'resumed' if resuming else 'fresh'} "
              f"process, {epochs} epochs in metrics.csv; doing: {what} {files}", flush=True)
    ok = True
    for f in FILES:
        a, b = digest(os.path.join(whole_dir, "run", f)), digest(os.path.join(run_dir, f))
        same = a == b
        ok &= same
        print(f"{f:24} {'identical' if same else 'DIFFERENT'} ({a}{'' if same else ' vs ' + b})")
    print(f"{len(kills)} kills, {starts} processes started; "
          + ("every file byte-identical to the uninterrupted run" if ok else "FILES DIFFER"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
