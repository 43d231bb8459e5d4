#!/usr/bin/env python3
"""The project's PyTorch peer: SAC updates per second, and batch-1 actor forwards per second, of
the same actor-critics as `autotelic bench sac` (src/learn/agent/), on the CPU.

What it measures
  sac_update_<tag>_t<threads>   updates/s: one SAC update on a batch of 256 (target with the
                                target critics, policy loss, twin-critic loss, an Adam step on
                                actor and critic, Polyak averaging every 2nd update), cycling
                                through 8 pre-made random batches; the policy noise is drawn
                                inside the timed loop. `autotelic bench sac` times the same.
  actor_fwd_b1_<tag>_t<threads> fwd/s: deterministic actor forward (tanh of the mean) on one
                                observation, what a rollout pays per control step.
  <tag> is `gn_vec`, `rn_vec`, `in_vec`, `ds_vec` or `flat`; with non-default widths it gets
  `_all` (all 15 block features on the edges), `_x3` (node width 3x) and `_stacked` (RN's and
  DS's second MLP) where the network depends on that setting. Each figure is the median of
  --repeats runs; '#' lines give the runs, the versions and the parameter counts, checked
  against the Rust networks' counts.

The networks (5 blocks; observation 85 = body 10 + 5 blocks x 15, the block's position first;
goal 30 = 10 `close` entries for unordered pairs, then 20 `above` entries for ordered pairs;
the networks see d = g - ag; action 4; every hidden layer 256 wide)
  Graph: directed edges (i, j), i != j, ordered (0,1), (0,2), ..., (1,0), ...; edge (i, j)
    carries [close{i,j}, above(i,j)] of d and belongs to node i's incoming set.
  GN  edge input  [body, act (critic), d[close, above], blk_i[:k], blk_j[:k]]  k = 3 or 15
      mp          Linear(ein, 256)-ReLU-Linear(256, eout)-ReLU, eout = 3 x actor ein (54)
      edge_att    one-head self-attention over each node's 4 edges, summed
      node input  [act (critic), body, blk_i (15), aggregate]  (actor 79, critic 83)
      phi         Linear(nin, 256)-ReLU-Linear(256, f x nin)-ReLU, f = --node-factor
      node_att    self-attention over the 5 nodes, summed
      rho         actor: Linear(f nin, 256)-ReLU, then `mean` and `log_std` Linear(256, 4);
                  critic: Linear(f nin, 256)-ReLU-Linear(256, 1)
      The twin critics share mp, edge_att and node_att; phi1/phi2 and rho1/rho2 are copies.
  IN  GN without the globals on the edges: edge input [d[close, above], blk_i, blk_j] (8), the
      same in actor and critic, eout = 3 x 8.
  RN  mp and edge_att over all 20 edges of a sample, summed, then rho (critic: rho1 and rho2
      read the same pooled vector).
  DS  no edges: node input [act (critic), body, blk_i, d[the 12 entries involving block i]],
      phi, node_att, rho as GN.
  --stacked (the paper's RN and DS): RN's mp is followed by mp_stack = Mlp2(eout, eout) on
      every edge (one for both critics), DS's phi by phi_stack (phi1_stack, phi2_stack in the
      critic), Linear-ReLU-Linear-ReLU of the same width.
  Flat actor l1 Linear(115, 256)-ReLU-l2 Linear(256, 256)-ReLU, mean / log_std heads;
      critic q1, q2: Sequential Linear(119, 256)-ReLU-Linear(256, 256)-ReLU-Linear(256, 1).
  Attention: q, k, v, dense = Linear(h, h); dense(softmax(q k^T / sqrt(h)) v), summed over the
  set. Init: Xavier-uniform weights and zero biases, except the attention layers (PyTorch's
  default). Parameter names are the Rust layouts' (PyTorch state_dict names and shapes).
  Policy: log_std clamped to [-20, 2], a = tanh(mean + eps std), log pi summed over the action
  with the tanh correction log(1 - a^2 + 1e-6).
  SAC: gamma 0.98, alpha 0.2 fixed, Adam lr 1e-3, target = 0.95 target + 0.05 online every 2nd
  update; y = r + gamma (min(Q1', Q2')(s', a') - alpha log pi(a'|s')); critic loss
  mse(q1, y) + mse(q2, y); policy loss mean(alpha log pi - min(q1_pi, q2_pi)), whose gradient
  reaches the actor's parameters only (the critic takes no gradient from it).

Command line
  python peers/sac_update.py [--archs gn,rn,flat] [--edge-features positions|all]
      [--node-factor 2|3] [--stacked] [--threads 1] [--batch 256] [--updates 100]
      [--warmup 10] [--repeats 3] [--act-fwd 2000] [--counts-only]
"""
import argparse
import math
import sys
import time

import torch
import torch.nn.functional as F
from torch import nn

from common import report

N_BLOCKS = 5
DIM_BODY = 10
DIM_BLOCK = 15
DIM_ACT = 4
HIDDEN = 256
DIM_OBS = DIM_BODY + N_BLOCKS * DIM_BLOCK  # 85
N_CLOSE = N_BLOCKS * (N_BLOCKS - 1) // 2  # 10
N_EDGES = N_BLOCKS * (N_BLOCKS - 1)  # 20
DIM_GOAL = N_CLOSE + N_EDGES  # 30

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
TANH_EPS = 1e-6
HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
GAMMA = 0.98
ALPHA = 0.2
LR = 1e-3
POLYAK = 0.95
TARGET_EVERY = 2
BATCH = 256

# (actor, critic) parameter counts of the Rust networks for 5 blocks (src/learn/agent/mod.rs,
# `autotelic nets`), keyed by the settings each network depends on.
RUST_COUNTS = {
    ("gn", "positions", 2): (234_956, 356_884),
    ("gn", "all", 3): (1_203_659, 1_533_170),
    ("in", "positions", 2): (115_066, 193_670),
    ("in", "all", 3): (818_659, 1_084_656),
    ("rn", "positions"): (46_758, 60_320),
    ("rn", "all"): (141_966, 173_960),
    ("ds", 2): (72_202, 133_886),
    ("ds", 3): (118_711, 209_736),
    ("rn", "positions", "stacked"): (74_716, 88_278),
    ("rn", "all", "stacked"): (206_860, 238_854),
    ("ds", 2, "stacked"): (110_420, 218_530),
    ("ds", 3, "stacked"): (175_910, 336_446),
    ("flat",): (97_544, 193_538),
}


# ------------------------------------------------------------------ the object graph
def close_index(a, b):
    """Goal index of close{a, b}: unordered pairs in lexicographic order."""
    a, b = min(a, b), max(a, b)
    return a * (2 * N_BLOCKS - a - 1) // 2 + (b - a - 1)


def above_index(a, b):
    """Goal index of above(a, b): after the close entries, ordered pairs in order."""
    return N_CLOSE + a * (N_BLOCKS - 1) + (b if b < a else b - 1)


EDGES = [(i, j) for i in range(N_BLOCKS) for j in range(N_BLOCKS) if i != j]
SENDER = torch.tensor([i for i, _ in EDGES])
RECEIVER = torch.tensor([j for _, j in EDGES])
EDGE_GOAL = torch.tensor([[close_index(i, j), above_index(i, j)] for i, j in EDGES])
# Deep sets: the goal entries involving block i (its close and both-way above), ascending.
BLOCK_GOAL = torch.tensor([
    sorted([close_index(i, j) for j in range(N_BLOCKS) if j != i]
           + [above_index(i, j) for j in range(N_BLOCKS) if j != i]
           + [above_index(j, i) for j in range(N_BLOCKS) if j != i])
    for i in range(N_BLOCKS)
])


def split_obs(obs):
    """(body (B, 10), blocks (B, 5, 15)) of a batch of observations."""
    return obs[:, :DIM_BODY], obs[:, DIM_BODY:].reshape(-1, N_BLOCKS, DIM_BLOCK)


def per_row(x, rows):
    """(B, w) -> (B, rows, w), the same vector on every row."""
    return x.unsqueeze(1).expand(-1, rows, -1)


def edge_inputs(obs, ag, g, per_block, act=None, globals_=True):
    """(B, 20, w): [body, act, d[close, above], blk_i[:k], blk_j[:k]] (globals only for GN, RN)."""
    body, blocks = split_obs(obs)
    d = g - ag
    parts = []
    if globals_:
        parts.append(per_row(body, N_EDGES))
        if act is not None:
            parts.append(per_row(act, N_EDGES))
    parts += [d[:, EDGE_GOAL], blocks[:, SENDER, :per_block], blocks[:, RECEIVER, :per_block]]
    return torch.cat(parts, dim=-1)


def node_inputs(obs, last, act=None):
    """(B, 5, w): [act, body, blk_i, last_i]; `last` is (B, 5, *): the aggregate or goal part."""
    body, blocks = split_obs(obs)
    parts = [] if act is None else [per_row(act, N_BLOCKS)]
    parts += [per_row(body, N_BLOCKS), blocks, last]
    return torch.cat(parts, dim=-1)


# ------------------------------------------------------------------ building blocks
def dense(inp, out):
    """nn.Linear with Xavier-uniform weights and zero biases."""
    layer = nn.Linear(inp, out)
    nn.init.xavier_uniform_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class Mlp2(nn.Module):
    """l1, l2: Linear-ReLU-Linear-ReLU (edge and node MLPs)."""

    def __init__(self, inp, out):
        super().__init__()
        self.l1 = dense(inp, HIDDEN)
        self.l2 = dense(HIDDEN, out)

    def forward(self, x):
        return F.relu(self.l2(F.relu(self.l1(x))))


class AttentionSum(nn.Module):
    """One-head self-attention over dim -2 of (..., L, h), summed over the set: (..., h)."""

    def __init__(self, h):
        super().__init__()
        self.q = nn.Linear(h, h)
        self.k = nn.Linear(h, h)
        self.v = nn.Linear(h, h)
        self.dense = nn.Linear(h, h)
        self.scale = 1.0 / math.sqrt(h)

    def forward(self, x):
        scores = self.q(x) @ self.k(x).transpose(-1, -2) * self.scale
        return self.dense(torch.softmax(scores, dim=-1) @ self.v(x)).sum(dim=-2)


class PolicyHead(nn.Module):
    """l1 Linear-ReLU, then `mean` and `log_std` Linear(256, 4) (raw log-std)."""

    def __init__(self, inp):
        super().__init__()
        self.l1 = dense(inp, HIDDEN)
        self.mean = dense(HIDDEN, DIM_ACT)
        self.log_std = dense(HIDDEN, DIM_ACT)

    def forward(self, x):
        h = F.relu(self.l1(x))
        return self.mean(h), self.log_std(h)


class QHead(nn.Module):
    """l1, l2: Linear-ReLU-Linear(256, 1)."""

    def __init__(self, inp):
        super().__init__()
        self.l1 = dense(inp, HIDDEN)
        self.l2 = dense(HIDDEN, 1)

    def forward(self, x):
        return self.l2(F.relu(self.l1(x)))


# ------------------------------------------------------------------ the networks
class Widths:
    """What the edges see of each block (3 or 15 values), the node MLP's width factor, and
    whether RN and DS stack a second edge or node MLP (the paper's agents)."""

    def __init__(self, edge_features="positions", node_factor=2, stacked=False):
        assert edge_features in ("positions", "all"), edge_features
        self.edge_features = edge_features
        self.per_block = 3 if edge_features == "positions" else DIM_BLOCK
        self.node_factor = node_factor
        self.stacked = stacked

    def edge_local(self):
        """Edge values besides the globals: 2 goal entries and both blocks."""
        return 2 + 2 * self.per_block

    def gn_edge_out(self):
        """Edge MLP output of GN and RN: 3 x the actor's edge input (54)."""
        return 3 * (DIM_BODY + self.edge_local())


class GraphActor(nn.Module):
    """GN (edge_globals) or IN actor: mp, edge_att, phi, node_att, rho."""

    def __init__(self, w, edge_globals=True):
        super().__init__()
        self.w, self.globals = w, edge_globals
        ein = DIM_BODY + w.edge_local() if edge_globals else w.edge_local()
        eout = w.gn_edge_out() if edge_globals else 3 * w.edge_local()
        nin = DIM_BODY + DIM_BLOCK + eout
        self.mp = Mlp2(ein, eout)
        self.edge_att = AttentionSum(eout)
        self.phi = Mlp2(nin, w.node_factor * nin)
        self.node_att = AttentionSum(w.node_factor * nin)
        self.rho = PolicyHead(w.node_factor * nin)

    def forward(self, obs, ag, g):
        e = self.mp(edge_inputs(obs, ag, g, self.w.per_block, None, self.globals))
        agg = self.edge_att(e.reshape(-1, N_BLOCKS, N_BLOCKS - 1, e.shape[-1]))
        return self.rho(self.node_att(self.phi(node_inputs(obs, agg))))


class GraphCritic(nn.Module):
    """GN or IN twin critics: mp, edge_att, phi1, phi2, node_att, rho1, rho2."""

    def __init__(self, w, edge_globals=True):
        super().__init__()
        self.w, self.globals = w, edge_globals
        ein = DIM_BODY + DIM_ACT + w.edge_local() if edge_globals else w.edge_local()
        eout = w.gn_edge_out() if edge_globals else 3 * w.edge_local()
        nin = DIM_ACT + DIM_BODY + DIM_BLOCK + eout
        self.mp = Mlp2(ein, eout)
        self.edge_att = AttentionSum(eout)
        self.phi1 = Mlp2(nin, w.node_factor * nin)
        self.phi2 = Mlp2(nin, w.node_factor * nin)
        self.node_att = AttentionSum(w.node_factor * nin)
        self.rho1 = QHead(w.node_factor * nin)
        self.rho2 = QHead(w.node_factor * nin)

    def forward(self, obs, act, ag, g):
        e = self.mp(edge_inputs(obs, ag, g, self.w.per_block, act, self.globals))
        agg = self.edge_att(e.reshape(-1, N_BLOCKS, N_BLOCKS - 1, e.shape[-1]))
        x = node_inputs(obs, agg, act)
        return (self.rho1(self.node_att(self.phi1(x))),
                self.rho2(self.node_att(self.phi2(x))))


class RelationActor(nn.Module):
    """RN actor: mp, edge_att over all 20 edges, rho."""

    def __init__(self, w):
        super().__init__()
        self.w = w
        eout = w.gn_edge_out()
        self.mp = Mlp2(DIM_BODY + w.edge_local(), eout)
        self.mp_stack = Mlp2(eout, eout) if w.stacked else None
        self.edge_att = AttentionSum(eout)
        self.rho = PolicyHead(eout)

    def forward(self, obs, ag, g):
        e = stacked(self.mp, self.mp_stack, edge_inputs(obs, ag, g, self.w.per_block))
        return self.rho(self.edge_att(e))


class RelationCritic(nn.Module):
    """RN twin critics: mp, edge_att, rho1, rho2 on the same pooled vector."""

    def __init__(self, w):
        super().__init__()
        self.w = w
        eout = w.gn_edge_out()
        self.mp = Mlp2(DIM_BODY + DIM_ACT + w.edge_local(), eout)
        self.mp_stack = Mlp2(eout, eout) if w.stacked else None
        self.edge_att = AttentionSum(eout)
        self.rho1 = QHead(eout)
        self.rho2 = QHead(eout)

    def forward(self, obs, act, ag, g):
        e = stacked(self.mp, self.mp_stack, edge_inputs(obs, ag, g, self.w.per_block, act))
        x = self.edge_att(e)
        return self.rho1(x), self.rho2(x)


def stacked(first, second, x):
    """`first`, then `second` when the network stacks one (RN's mp_stack, DS's phi_stack)."""
    y = first(x)
    return y if second is None else second(y)


def set_goal_part(ag, g):
    """(B, 5, 12): the entries of g - ag involving each block (deep sets)."""
    return (g - ag)[:, BLOCK_GOAL]


class SetActor(nn.Module):
    """DS actor: phi on [body, blk_i, goal part of i], node_att, rho."""

    def __init__(self, w):
        super().__init__()
        nin = DIM_BODY + DIM_BLOCK + BLOCK_GOAL.shape[1]  # 37
        nout = w.node_factor * nin
        self.phi = Mlp2(nin, nout)
        self.phi_stack = Mlp2(nout, nout) if w.stacked else None
        self.node_att = AttentionSum(nout)
        self.rho = PolicyHead(nout)

    def forward(self, obs, ag, g):
        x = node_inputs(obs, set_goal_part(ag, g))
        return self.rho(self.node_att(stacked(self.phi, self.phi_stack, x)))


class SetCritic(nn.Module):
    """DS twin critics: phi1, phi2, node_att (one for both), rho1, rho2."""

    def __init__(self, w):
        super().__init__()
        nin = DIM_ACT + DIM_BODY + DIM_BLOCK + BLOCK_GOAL.shape[1]  # 41
        nout = w.node_factor * nin
        self.phi1 = Mlp2(nin, nout)
        self.phi2 = Mlp2(nin, nout)
        self.phi1_stack = Mlp2(nout, nout) if w.stacked else None
        self.phi2_stack = Mlp2(nout, nout) if w.stacked else None
        self.node_att = AttentionSum(nout)
        self.rho1 = QHead(nout)
        self.rho2 = QHead(nout)

    def forward(self, obs, act, ag, g):
        x = node_inputs(obs, set_goal_part(ag, g), act)
        return (self.rho1(self.node_att(stacked(self.phi1, self.phi1_stack, x))),
                self.rho2(self.node_att(stacked(self.phi2, self.phi2_stack, x))))


class FlatActor(nn.Module):
    """Flat actor: l1, l2, mean, log_std on [obs, g - ag]."""

    def __init__(self, w=None):
        super().__init__()
        self.l1 = dense(DIM_OBS + DIM_GOAL, HIDDEN)
        self.l2 = dense(HIDDEN, HIDDEN)
        self.mean = dense(HIDDEN, DIM_ACT)
        self.log_std = dense(HIDDEN, DIM_ACT)

    def forward(self, obs, ag, g):
        h = F.relu(self.l2(F.relu(self.l1(torch.cat([obs, g - ag], dim=-1)))))
        return self.mean(h), self.log_std(h)


def q_mlp():
    """Sequential Linear-ReLU-Linear-ReLU-Linear(1): items 0, 2, 4."""
    return nn.Sequential(dense(DIM_OBS + DIM_GOAL + DIM_ACT, HIDDEN), nn.ReLU(),
                         dense(HIDDEN, HIDDEN), nn.ReLU(), dense(HIDDEN, 1))


class FlatCritic(nn.Module):
    """Flat twin critics q1, q2 on [obs, g - ag, act]."""

    def __init__(self, w=None):
        super().__init__()
        self.q1 = q_mlp()
        self.q2 = q_mlp()

    def forward(self, obs, act, ag, g):
        x = torch.cat([obs, g - ag, act], dim=-1)
        return self.q1(x), self.q2(x)


NETWORKS = {
    "gn": (lambda w: GraphActor(w, True), lambda w: GraphCritic(w, True)),
    "in": (lambda w: GraphActor(w, False), lambda w: GraphCritic(w, False)),
    "rn": (RelationActor, RelationCritic),
    "ds": (SetActor, SetCritic),
    "flat": (FlatActor, FlatCritic),
}


# ------------------------------------------------------------------ SAC
def squashed_gaussian(mean, log_std_raw, eps):
    """a = tanh(mean + eps std) and log pi(a) (B, 1), log_std clamped to [-20, 2]."""
    log_std = log_std_raw.clamp(LOG_STD_MIN, LOG_STD_MAX)
    a = torch.tanh(mean + eps * log_std.exp())
    log_normal = -0.5 * eps * eps - log_std - HALF_LOG_2PI
    return a, (log_normal - torch.log(1.0 - a * a + TANH_EPS)).sum(dim=-1, keepdim=True)


class Sac:
    """Actor, twin critics, target critics (a copy, no gradients), one Adam each."""

    def __init__(self, arch, widths):
        make_actor, make_critic = NETWORKS[arch]
        self.actor = make_actor(widths)
        self.critic = make_critic(widths)
        self.target = make_critic(widths)
        self.target.load_state_dict(self.critic.state_dict())
        self.target.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=LR)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=LR)
        self.updates = 0

    def gradients(self, batch, eps_next=None, eps_pi=None):
        """Both losses and their gradients (in .grad), parameters unchanged.
        Returns (critic loss, policy loss, y) as tensors."""
        obs, ag, g, obs_next, ag_next, actions, rewards = batch
        if eps_next is None:
            eps_next = torch.randn(obs.shape[0], DIM_ACT)
        if eps_pi is None:
            eps_pi = torch.randn(obs.shape[0], DIM_ACT)
        with torch.no_grad():
            a_next, logp_next = squashed_gaussian(*self.actor(obs_next, ag_next, g), eps_next)
            q1_t, q2_t = self.target(obs_next, a_next, ag_next, g)
            y = rewards + GAMMA * (torch.min(q1_t, q2_t) - ALPHA * logp_next)
        pi, logp = squashed_gaussian(*self.actor(obs, ag, g), eps_pi)
        q1_pi, q2_pi = self.critic(obs, pi, ag, g)
        policy_loss = (ALPHA * logp - torch.min(q1_pi, q2_pi)).mean()
        q1, q2 = self.critic(obs, actions, ag, g)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        policy_loss.backward(inputs=list(self.actor.parameters()))
        critic_loss.backward(inputs=list(self.critic.parameters()))
        return critic_loss.detach(), policy_loss.detach(), y

    def step(self):
        """Adam on actor and critic; every 2nd update, the Polyak average of the targets."""
        self.actor_opt.step()
        self.critic_opt.step()
        self.updates += 1
        if self.updates % TARGET_EVERY == 0:
            with torch.no_grad():
                for t, p in zip(self.target.parameters(), self.critic.parameters()):
                    t.mul_(POLYAK).add_(p, alpha=1.0 - POLYAK)

    def update(self, batch):
        self.gradients(batch)
        self.step()


def random_batch(n, gen):
    """Standard-normal observations, the next ones 0.01 away, +-1 goals (ag_next = ag),
    uniform actions in [-1, 1], rewards 0 or -1: (obs, ag, g, obs_next, ag_next, act, r)."""
    obs = torch.randn(n, DIM_OBS, generator=gen)
    obs_next = obs + 0.01 * torch.randn(n, DIM_OBS, generator=gen)
    g = torch.randint(0, 2, (n, DIM_GOAL), generator=gen).float() * 2 - 1
    ag = torch.randint(0, 2, (n, DIM_GOAL), generator=gen).float() * 2 - 1
    actions = torch.rand(n, DIM_ACT, generator=gen) * 2 - 1
    rewards = -torch.randint(0, 2, (n, 1), generator=gen).float()
    return obs, ag, g, obs_next, ag.clone(), actions, rewards


# ------------------------------------------------------------------ counts and timing
def n_params(module):
    return sum(p.numel() for p in module.parameters())


def rust_key(arch, w):
    """The settings `arch` depends on, as in RUST_COUNTS."""
    if arch in ("gn", "in"):
        return (arch, w.edge_features, w.node_factor)
    stack = ("stacked",) if w.stacked else ()
    if arch == "rn":
        return (arch, w.edge_features) + stack
    if arch == "ds":
        return (arch, w.node_factor) + stack
    return (arch,)


def tag(arch, w):
    """Figure name part: gn_vec, rn_vec, in_vec, ds_vec or flat, plus _all / _x3."""
    key = rust_key(arch, w)
    name = arch if arch == "flat" else f"{arch}_vec"
    if "all" in key:
        name += "_all"
    if 3 in key:
        name += "_x3"
    if "stacked" in key:
        name += "_stacked"
    return name


def check_counts(arch, w, sac):
    """Prints the parameter counts and the Rust ones; False on a mismatch."""
    ours = (n_params(sac.actor), n_params(sac.critic))
    want = RUST_COUNTS.get(rust_key(arch, w))
    if want is None:
        verdict, ok = "no Rust count for this setting", True
    else:
        ok = ours == want
        verdict = f"autotelic {want[0]} / {want[1]}: {'match' if ok else 'MISMATCH'}"
    print(f"# {tag(arch, w)}: params actor={ours[0]} critic={ours[1]} ({verdict})")
    return ok


def time_updates(sac, batch, n_updates, warmup, repeats):
    gen = torch.Generator().manual_seed(1)
    batches = [random_batch(batch, gen) for _ in range(8)]
    for i in range(warmup):
        sac.update(batches[i % 8])
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(n_updates):
            sac.update(batches[i % 8])
        runs.append(n_updates / (time.perf_counter() - start))
    return runs


def time_actor(actor, n_fwd, repeats):
    gen = torch.Generator().manual_seed(2)
    obs, ag, g, *_ = random_batch(16, gen)
    rows = [(obs[r:r + 1], ag[r:r + 1], g[r:r + 1]) for r in range(16)]
    runs = []
    with torch.inference_mode():
        for i in range(200):
            torch.tanh(actor(*rows[i % 16])[0])
        for _ in range(repeats):
            start = time.perf_counter()
            for i in range(n_fwd):
                torch.tanh(actor(*rows[i % 16])[0])
            runs.append(n_fwd / (time.perf_counter() - start))
    return runs


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--archs", default="gn,rn,flat", help="comma-separated: gn,rn,in,ds,flat")
    ap.add_argument("--edge-features", default="positions", choices=["positions", "all"])
    ap.add_argument("--node-factor", type=int, default=2, choices=[2, 3])
    ap.add_argument("--stacked", action="store_true",
                    help="RN and DS stack a second edge or node MLP (the paper's agents)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=BATCH)
    ap.add_argument("--updates", type=int, default=100, help="timed updates per run")
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--act-fwd", type=int, default=2000, help="batch-1 actor forwards per run")
    ap.add_argument("--counts-only", action="store_true", help="check the counts, time nothing")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    print(f"# torch={torch.__version__} threads={torch.get_num_threads()} "
          f"interop={torch.get_num_interop_threads()} python={sys.version.split()[0]}")
    w = Widths(args.edge_features, args.node_factor, args.stacked)
    all_ok = True
    for arch in args.archs.split(","):
        torch.manual_seed(0)
        sac = Sac(arch, w)
        all_ok &= check_counts(arch, w, sac)
        if args.counts_only:
            continue
        name = tag(arch, w)
        print(f"# {name}: batch={args.batch} updates/run={args.updates} warmup={args.warmup}")
        runs = time_updates(sac, args.batch, args.updates, args.warmup, args.repeats)
        report(f"sac_update_{name}_t{args.threads}", runs, "updates/s")
        report(f"actor_fwd_b1_{name}_t{args.threads}",
               time_actor(sac.actor, args.act_fwd, args.repeats), "fwd/s")
    if not all_ok:
        sys.exit("parameter counts differ from the Rust networks")


if __name__ == "__main__":
    main()
