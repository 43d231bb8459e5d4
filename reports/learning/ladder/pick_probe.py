"""The pick-and-place rung's evaluation episodes, per window of epochs: success split by how high
the target is, and whether the block was carried (held off the table for a while) at all.

    pip install mcap mcap-protobuf-support protobuf zstandard
    python pick_probe.py runs/p1-flat-0/trace.mcap [EPOCHS_PER_ROW]

One block, continuous goals (`air_target_p`, docs/departures.md#air-targets). A target is
"table" when it is at the resting height, "low" when raised by up to 5 cm (a block pushed
under it still counts: success is a distance below 5 cm), "air" when raised by more. An episode
"carries" when the block's centre is 2 cm or more above its resting height for 10 or more of
the 50 steps (0.4 s): a lift, not a tip or a bump. Reads the trace as a stream, so a run cut
short reads up to its last whole chunk.
"""

import collections
import math
import sys

from probe_eval import PHASE_EVAL, records

REST_Z_M = 0.425
SUCCESS_M = 0.05
LOW_M = 0.05
LIFTED_M = 0.02
CARRY_STEPS = 10


def main(path, per_row):
    starts, steps = {}, collections.defaultdict(list)
    for topic, msg in records(path):
        if topic == "/episode/start":
            starts[msg.episode_id] = msg
        elif topic == "/episode/step":
            steps[msg.episode_id].append(msg)
    rows = collections.defaultdict(list)
    for eid, st in starts.items():
        ss = steps[eid]
        if st.phase != PHASE_EVAL or not ss or len(st.desired_goal) != 3:
            continue
        goal = list(st.desired_goal)
        lift = goal[2] - REST_Z_M
        kind = "table" if lift < 1e-6 else ("low" if lift <= LOW_M else "air")
        block = [list(s.observation[10:13]) for s in ss]
        lifted = sum(b[2] >= REST_Z_M + LIFTED_M for b in block)
        rows[st.epoch // per_row].append({
            "kind": kind,
            "success": math.dist(block[-1], goal) < SUCCESS_M,
            "carry": lifted >= CARRY_STEPS,
            "top_m": max(b[2] for b in block) - REST_Z_M,
        })
    print("epochs,episodes,success,table_targets,table_success,low_targets,low_success,"
          "air_targets,air_success,carried,highest_block_lift_m")
    for r in sorted(rows):
        v = rows[r]
        def rate(kind):
            w = [x for x in v if x["kind"] == kind]
            return len(w), (sum(x["success"] for x in w) / len(w) if w else float("nan"))
        (nt, st_), (nl, sl), (na, sa) = rate("table"), rate("low"), rate("air")
        ok = sum(x["success"] for x in v) / len(v)
        carried = sum(x["carry"] for x in v) / len(v)
        top = max(x["top_m"] for x in v)
        print(f"{r * per_row}-{r * per_row + per_row - 1},{len(v)},{ok:.3f},{nt},{st_:.3f},{nl},"
              f"{sl:.3f},{na},{sa:.3f},{carried:.3f},{top:.3f}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 10)
