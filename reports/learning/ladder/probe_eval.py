"""What the evaluation episodes of a training trace do, epoch by epoch: how far the gripper gets
to the nearest block, how far the blocks move, how far they end from a continuous goal's
targets, where the gripper ends, and how often actions saturate.

    pip install mcap mcap-protobuf-support protobuf zstandard
    python probe_eval.py runs/c2-flat-0/trace.mcap

Reads the trace as a stream (a run still in progress, or one cut short, reads up to its last
whole chunk). Observation layout (docs/world.md#observation): the grip point at 0..3, block i's
position at 10 + 15 i .. 10 + 15 i + 3.
"""

import collections
import math
import sys

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

PHASE_EVAL = 2


def records(path):
    schemas, channels, decoders = {}, {}, {}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    if ch.schema_id not in decoders:
                        decoders[ch.schema_id] = factory.decoder_for(ch.message_encoding, schemas[ch.schema_id])
                    yield ch.topic, decoders[ch.schema_id](rec.data)
        except Exception as e:  # a cut file ends the stream
            print(f"# stream ends: {type(e).__name__}", file=sys.stderr)


def main(path):
    n_blocks, starts, steps = None, {}, collections.defaultdict(list)
    for topic, msg in records(path):
        if topic == "/run/header":
            n_blocks = msg.n_blocks
        elif topic == "/episode/start":
            starts[msg.episode_id] = msg
        elif topic == "/episode/step":
            steps[msg.episode_id].append(msg)
    continuous = None
    by_epoch = collections.defaultdict(list)
    for eid, st in starts.items():
        ss = steps[eid]
        if st.phase != PHASE_EVAL or not ss:
            continue
        blocks = lambda o: [o[10 + 15 * i: 13 + 15 * i] for i in range(n_blocks)]
        obs = [list(st.initial_observation)] + [list(s.observation) for s in ss]
        b0, bt = blocks(obs[0]), blocks(obs[-1])
        g = list(st.desired_goal)
        continuous = len(g) == 3 * n_blocks
        to_target = lambda bs: sum(math.dist(bs[i], g[3 * i: 3 * i + 3]) for i in range(n_blocks)) / n_blocks
        acts = [list(s.action) for s in ss]
        by_epoch[st.epoch].append({
            "disp": max(math.dist(a, b) for a, b in zip(b0, bt)),
            "reach": min(min(math.dist(o[0:3], b) for b in blocks(o)) for o in obs),
            "start": to_target(b0) if continuous else float("nan"),
            "end": to_target(bt) if continuous else float("nan"),
            "grip_z": obs[-1][2],
            "sat": sum(abs(a) > 0.95 for act in acts for a in act) / (4 * len(acts)),
        })
    print("epoch,episodes,max_block_displacement_m,min_grip_block_m,moved_2cm,"
          "target_distance_start_m,target_distance_end_m,final_grip_z_m,saturated_actions")
    for e in sorted(by_epoch):
        v = by_epoch[e]
        m = lambda k: sum(x[k] for x in v) / len(v)
        moved = sum(x["disp"] > 0.02 for x in v) / len(v)
        print(f"{e},{len(v)},{m('disp'):.3f},{m('reach'):.3f},{moved:.2f},"
              f"{m('start'):.3f},{m('end'):.3f},{m('grip_z'):.3f},{m('sat'):.2f}")


if __name__ == "__main__":
    main(sys.argv[1])
