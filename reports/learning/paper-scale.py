#!/usr/bin/env python3
"""The paper's protocol on paper: wall time and core-hours from measured speeds.

Reads the output of `bash reports/bench/sac.sh` (its lines after "# the paper's semantic
networks": `sac_updates_per_sec_ARCH`, `actor_forward_per_sec_ARCH`, and the
`rollout_steps_per_sec_flat` line for the world's own speed) and projects the paper's
protocol: 5 agents (S-GN, S-IN, S-RN, S-DS, S-Flat) x 5 seeds x 150 epochs, each run with 24
workers (24 MPI ranks of one worker, one core each), an epoch being 50 cycles of 2 episodes of
200 steps per worker and 30 updates of 24 x 256 samples, evaluation on 264 goals spread over
the workers, a checkpoint every CHECKPOINT_EVERY epochs.

    python3 reports/learning/paper-scale.py reports/bench/sac-2026-12-20-evening.txt [CHECKPOINT_EVERY]

Each figure is a range: the low end takes each network's faster measured repeat, 5% slower
gradients beside 23 others, the faster measured gradient chain and a checkpoint at 1 GB/s; the
high end the slower repeat, 25% slower gradients (the 5-25% measured beside a second batch on
2 cores, reports/bench/mpi.md), the slower chain and 0.4 GB/s. What is not measured (how 24
concurrent batches share a node's memory bandwidth) is outside both ends. This supersedes the
projection of reports/bench/mpi.md, whose low end had no slowdown, whose rollouts were the
refactor's networks' and whose checkpoints were full from the first epoch.
"""
import re
import sys

AGENTS = ["gn", "in", "rn", "ds", "flat"]
SEEDS = 5
EPOCHS = 150
WORKERS = 24
UPDATES_PER_EPOCH = 50 * 30
ROLLOUT_STEPS_PER_EPOCH = 50 * 2 * 200  # per worker
EVAL_STEPS_PER_EPOCH = (11 * 24 // WORKERS) * 200  # per worker: 11 classes x 24 goals
CHECKPOINT_EVERY = 1  # the configs' checkpoint_every_epochs; a second argument overrides it
# One worker's replay buffer, full (5,000 episodes of 5 blocks: reports/bench/mpi.md).
BUFFER_BYTES_PER_WORKER = 479e6
BUFFER_FULL_AFTER_EPOCHS = 50
# Gradient values (actor + critic parameters) at the paper's widths (`autotelic bench sac`).
GRADIENT_VALUES = {
    "gn": 1_203_659 + 1_533_170,
    "in": 818_659 + 1_084_656,
    "rn": 206_860 + 238_854,
    "ds": 175_910 + 336_446,
    "flat": 97_544 + 193_538,
}
# The 2-rank chain (one hop and one broadcast), timed with the ranks in step
# (reports/bench/mpi.md): S-GN's 2,736,833 values in 6.31-11.78 ms, 1.15-2.15 ns per value per
# transfer; S-RN's 445,718 in 0.87-1.03 ms, 0.98-1.16 ns. The large networks (GN, IN) take
# S-GN's rate, the small ones (RN, DS, Flat) S-RN's. 24 ranks: the running sum passes 23 ranks
# in pipelined pieces of 64 Ki values (the values once plus 22 pieces), then a broadcast tree
# about 5 levels deep sends the result on.
NS_PER_VALUE = {"large": (1.15, 2.15), "small": (0.98, 1.16)}
CHAIN_RATE = {"gn": "large", "in": "large", "rn": "small", "ds": "small", "flat": "small"}
PIECE_VALUES = 65536
# The measured update rate already holds the Adam step on the summed gradient.
GRADIENT_SLOWDOWN = (1.05, 1.25)
CHECKPOINT_BYTES_PER_S = (1.0e9, 0.4e9)


def parse(path):
    rates = {}
    paper = False
    with open(path) as f:
        for line in f:
            if line.startswith("# the paper's semantic networks"):
                paper = True
                continue
            m = re.match(r"^(sac_updates_per_sec|actor_forward_per_sec|rollout_steps_per_sec)_(\w+) ([0-9.]+)", line)
            if not m:
                continue
            kind, arch, value = m.group(1), m.group(2), float(m.group(3))
            if kind == "rollout_steps_per_sec" or paper:
                rates.setdefault((kind, arch), []).append(value)
    return rates


def world_steps_per_sec(rates):
    # The rollout benchmark is a world step plus a batch-1 forward (5 blocks). Flat's forward
    # is the cheapest (about 13 us of its 110-120 us), so its rollout rate stands for the
    # world's own, a little low.
    rollout = rates.get(("rollout_steps_per_sec", "flat"))
    if not rollout:
        sys.exit("paper-scale.py: no rollout_steps_per_sec_flat line in the input")
    return max(rollout), min(rollout)


def run_hours(arch, rates, world, end):
    ups = rates.get(("sac_updates_per_sec", arch))
    fwd = rates.get(("actor_forward_per_sec", arch))
    if not ups or not fwd:
        sys.exit(f"paper-scale.py: no paper-width figures for {arch} in the input")
    pick = max if end == 0 else min
    values = GRADIENT_VALUES[arch]
    grad = 1.0 / pick(ups) * GRADIENT_SLOWDOWN[end]
    chain = (values * 6 + 22 * PIECE_VALUES) * NS_PER_VALUE[CHAIN_RATE[arch]][end] * 1e-9
    step = 1.0 / world[end] + 1.0 / pick(fwd)
    per_epoch = UPDATES_PER_EPOCH * (grad + chain)
    per_epoch += (ROLLOUT_STEPS_PER_EPOCH + EVAL_STEPS_PER_EPOCH) * step
    total = per_epoch * EPOCHS
    for epoch in range(EPOCHS):
        # A checkpoint every CHECKPOINT_EVERY epochs (0: none but the last), and always after
        # the last epoch. The buffers fill over the first epochs.
        every = CHECKPOINT_EVERY > 0 and epoch % CHECKPOINT_EVERY == CHECKPOINT_EVERY - 1
        if every or epoch == EPOCHS - 1:
            fill = min(1.0, (epoch + 1) / BUFFER_FULL_AFTER_EPOCHS)
            total += WORKERS * BUFFER_BYTES_PER_WORKER * fill / CHECKPOINT_BYTES_PER_S[end]
    return total / 3600, per_epoch


def makespan(durations, nodes):
    # Longest first onto the node that frees first: one run per 24-core node at a time.
    free = [0.0] * nodes
    for d in sorted(durations, reverse=True):
        i = free.index(min(free))
        free[i] += d
    return max(free)


def main():
    global CHECKPOINT_EVERY
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: paper-scale.py SAC_SH_OUTPUT [CHECKPOINT_EVERY_EPOCHS]")
    if len(sys.argv) == 3:
        CHECKPOINT_EVERY = int(sys.argv[2])
    rates = parse(sys.argv[1])
    world = world_steps_per_sec(rates)
    span = f"{world[1]:.0f}" if world[0] == world[1] else f"{world[1]:.0f}-{world[0]:.0f}"
    print(f"world: {span} control steps/s; checkpoint every {CHECKPOINT_EVERY} epoch(s)\n")
    print("| agent | updates/s, one batch of 256 | s per epoch, checkpoints aside | one run of 150 epochs | its core-hours (24 cores) |")
    print("| --- | --- | --- | --- | --- |")
    runs = ([], [])
    for arch in AGENTS:
        lo, lo_epoch = run_hours(arch, rates, world, 0)
        hi, hi_epoch = run_hours(arch, rates, world, 1)
        ups = rates[("sac_updates_per_sec", arch)]
        runs[0].extend([lo] * SEEDS)
        runs[1].extend([hi] * SEEDS)
        name = "S-" + (arch.upper() if arch != "flat" else "Flat")
        print(f"| {name} | {min(ups):.2f}-{max(ups):.2f} | {lo_epoch:,.0f}-{hi_epoch:,.0f} | "
              f"{lo:.1f}-{hi:.1f} h | {lo * WORKERS:,.0f}-{hi * WORKERS:,.0f} |")
    lo_total, hi_total = sum(runs[0]), sum(runs[1])
    print(f"\nAll {len(runs[0])} runs: {lo_total * WORKERS:,.0f}-{hi_total * WORKERS:,.0f} core-hours.\n")
    print("| nodes of 24 cores | wall time of the protocol (runs longest first, one per node at a time) |")
    print("| --- | --- |")
    for nodes in (1, 4, 8, 25):
        lo, hi = makespan(runs[0], nodes), makespan(runs[1], nodes)
        print(f"| {nodes} | {lo:,.0f}-{hi:,.0f} h ({lo / 24:.1f}-{hi / 24:.1f} days) |")


if __name__ == "__main__":
    main()
