#!/usr/bin/env python3
"""Reference values of one SAC update of sac_update.py's GN, RN and Flat networks (5 blocks,
semantic goals, block positions on the edges, node width 2x), in the fixture format that the
Rust test reads (fixtures/reference/, src/learn/agent/reference.rs); or a replay of committed
reference values through these networks, to check that they compute the same function.

What it writes, per architecture: OUT_DIR/<arch>.f32 (every array, little-endian float32,
row-major, concatenated) and OUT_DIR/<arch>.json ({"arch", "floats", "arrays": [{"name",
"shape", "offset"}]}, offsets in floats, in file order). Arrays, in this order:
  actor/<name>, critic/<name>        initial parameters (state_dict names and shapes, weight
                                     out x in); the target critic starts as a copy
  obs, ag, g, obs_next, ag_next, actions, rewards   the batch (256)
  eps_next, eps_pi                   the standard-normal noise of the two policy samples
  grad_actor/<name>, grad_critic/<name>   gradients of the policy loss and of the critic loss
  new_actor/<name>, new_critic/<name>     parameters after one Adam step (lr 1e-3, fresh state)
  y                                  the critic target; losses = [critic loss, policy loss]
Weights from torch.manual_seed(0); batch, then eps_next, then eps_pi from a generator seeded 1.

With --compare DIR it instead loads DIR/<arch>.{json,f32} (the committed fixtures), puts their
weights into these networks (the names, order and shapes must be equal), replays the update
with their batch and noise, and prints the largest differences; it exits non-zero when the
losses, y or a gradient differ beyond float32 rounding.

Command line
  python peers/export_reference.py OUT_DIR [--archs gn,rn,flat]
  python peers/export_reference.py --compare fixtures/reference [--archs gn,rn,flat]
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sac_update as S  # noqa: E402

# Differences allowed in --compare: relative for the losses, scaled by the array's largest
# value for y and the gradients (the gradient scale floored at 1e-4 of the network's largest).
TOL_LOSS = 1e-4
TOL_Y = 1e-4
TOL_GRAD = 2e-3
GRAD_FLOOR = 1e-4


def params(prefix, module):
    return [(f"{prefix}/{k}", v.detach().clone()) for k, v in module.state_dict().items()]


def grads(prefix, module):
    return [(f"{prefix}/{k}", p.grad.detach().clone()) for k, p in module.named_parameters()]


def one_update(arch):
    """The arrays of one fixed SAC update, in file order."""
    torch.manual_seed(0)
    sac = S.Sac(arch, S.Widths())
    gen = torch.Generator().manual_seed(1)
    batch = S.random_batch(S.BATCH, gen)
    eps_next = torch.randn(S.BATCH, S.DIM_ACT, generator=gen)
    eps_pi = torch.randn(S.BATCH, S.DIM_ACT, generator=gen)
    out = params("actor", sac.actor) + params("critic", sac.critic)
    names = ["obs", "ag", "g", "obs_next", "ag_next", "actions", "rewards"]
    out += list(zip(names, batch)) + [("eps_next", eps_next), ("eps_pi", eps_pi)]
    critic_loss, policy_loss, y = sac.gradients(batch, eps_next, eps_pi)
    out += grads("grad_actor", sac.actor) + grads("grad_critic", sac.critic)
    sac.step()
    out += params("new_actor", sac.actor) + params("new_critic", sac.critic)
    out += [("y", y), ("losses", torch.stack([critic_loss, policy_loss]))]
    return out, (critic_loss.item(), policy_loss.item())


def write_fixture(out_dir, arch, arrays):
    index, offset = [], 0
    with open(os.path.join(out_dir, f"{arch}.f32"), "wb") as f:
        for name, t in arrays:
            a = t.numpy().astype("<f4", copy=False)
            f.write(np.ascontiguousarray(a).tobytes())
            index.append({"name": name, "shape": list(a.shape), "offset": offset})
            offset += a.size
    with open(os.path.join(out_dir, f"{arch}.json"), "w") as f:
        json.dump({"arch": arch, "floats": offset, "arrays": index}, f, indent=0)
        f.write("\n")
    return len(index), offset


def read_fixture(ref_dir, arch):
    """{name: tensor} in file order."""
    with open(os.path.join(ref_dir, f"{arch}.json")) as f:
        index = json.load(f)
    flat = np.fromfile(os.path.join(ref_dir, f"{arch}.f32"), dtype="<f4")
    assert flat.size == index["floats"], "size differs from the index"
    arrays = {}
    for a in index["arrays"]:
        n = int(np.prod(a["shape"])) if a["shape"] else 1
        chunk = flat[a["offset"]:a["offset"] + n].reshape(a["shape"])
        arrays[a["name"]] = torch.from_numpy(chunk.astype(np.float32))
    return arrays


def under(arrays, prefix):
    return {k[len(prefix) + 1:]: v for k, v in arrays.items() if k.startswith(prefix + "/")}


def max_abs(t):
    return t.abs().max().item()


def compare(ref_dir, arch):
    """Replays the committed update of `arch`; returns True when it agrees."""
    ref = read_fixture(ref_dir, arch)
    sac = S.Sac(arch, S.Widths())
    for prefix, module in (("actor", sac.actor), ("critic", sac.critic)):
        theirs = under(ref, prefix)
        ours = module.state_dict()
        assert list(theirs) == list(ours), f"{arch} {prefix}: parameter names or order differ"
        for k, v in ours.items():
            assert tuple(theirs[k].shape) == tuple(v.shape), f"{arch} {prefix}/{k}: shape"
        module.load_state_dict(theirs)
    sac.target.load_state_dict(sac.critic.state_dict())
    batch = tuple(ref[k] for k in ("obs", "ag", "g", "obs_next", "ag_next", "actions", "rewards"))
    critic_loss, policy_loss, y = sac.gradients(batch, ref["eps_next"], ref["eps_pi"])
    lc = abs(critic_loss.item() - ref["losses"][0].item()) / abs(ref["losses"][0].item())
    lp = abs(policy_loss.item() - ref["losses"][1].item()) / abs(ref["losses"][1].item())
    ey = max_abs(y - ref["y"]) / max_abs(ref["y"])
    print(f"# {arch}: critic loss {critic_loss.item():.6f} (committed {ref['losses'][0]:.6f}, "
          f"rel {lc:.1e}); policy loss {policy_loss.item():.6f} (committed "
          f"{ref['losses'][1]:.6f}, rel {lp:.1e}); y err {ey:.1e}")
    ok = lc < TOL_LOSS and lp < TOL_LOSS and ey < TOL_Y
    init = {n: p.detach().clone() for n, p in sac.critic.named_parameters()}
    init.update({"a:" + n: p.detach().clone() for n, p in sac.actor.named_parameters()})
    for net, module in (("actor", sac.actor), ("critic", sac.critic)):
        theirs = under(ref, f"grad_{net}")
        floor = GRAD_FLOOR * max(max_abs(v) for v in theirs.values())
        worst, where = 0.0, ""
        for k, p in module.named_parameters():
            e = max_abs(p.grad - theirs[k]) / max(max_abs(theirs[k]), floor)
            if e > worst:
                worst, where = e, k
        print(f"#   grad_{net}: worst scaled err {worst:.1e} ({where})")
        ok &= worst < TOL_GRAD
    sac.step()
    # Adam's first step moves each parameter by about lr sign(g): compare the moves in lr.
    for net, module, key in (("actor", sac.actor, "a:"), ("critic", sac.critic, "")):
        theirs = under(ref, f"new_{net}")
        worst, off = 0.0, 0
        for k, p in module.named_parameters():
            d = ((p.detach() - init[key + k]) - (theirs[k] - init[key + k])).abs() / S.LR
            worst = max(worst, d.max().item())
            off += int((d > 1e-2).sum())
        print(f"#   new_{net}: worst move difference {worst:.1e} lr, {off} values off by > 0.01 lr"
              f" (near-zero gradients, where Adam's step follows the gradient's rounding)")
    print(f"# {arch}: {'agrees' if ok else 'DIFFERS'}")
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out_dir", nargs="?", help="folder for <arch>.f32 and <arch>.json")
    ap.add_argument("--archs", default="gn,rn,flat")
    ap.add_argument("--compare", metavar="DIR", help="replay DIR's committed values instead")
    args = ap.parse_args()
    torch.set_num_threads(1)
    archs = args.archs.split(",")
    if args.compare:
        results = [compare(args.compare, a) for a in archs]
        sys.exit(0 if all(results) else 1)
    if not args.out_dir:
        ap.error("OUT_DIR or --compare DIR")
    os.makedirs(args.out_dir, exist_ok=True)
    for arch in archs:
        arrays, (lc, lp) = one_update(arch)
        n, floats = write_fixture(args.out_dir, arch, arrays)
        print(f"{arch}: {n} arrays, {floats} floats; critic loss {lc:.6f}, policy loss {lp:.6f}")


if __name__ == "__main__":
    main()
