"""SAC + HER on MuJoCo FetchPush-v4 or FetchPickAndPlace-v4 (gymnasium-robotics), one worker,
one thread: the reference point for the block-world ladder in this directory.

The hyperparameters are the ladder runs' (`c2-flat.toml`): Flat networks 2 x 256 on [observation, g - ag], batch 256, lr
1e-3, gamma 0.98, alpha 0.2 fixed, polyak 0.95 every 2 updates, HER future with p = 0.8,
normalisers clipped to +-5 with a 0.01 std floor, 50 cycles of 2 episodes (50 steps) and 40
updates per epoch, 20 deterministic evaluation episodes per epoch. The reward is this project's
convention (1 when the block is within 5 cm of its target, else 0).

    python sac_her_fetch.py --minutes 25 --seed 0 > fetchpush-sac-her.csv
    python sac_her_fetch.py --env FetchPickAndPlace-v4 --air-max-m 0.2 --minutes 50 --seed 0 \
        > fetchpickandplace-sac-her-0.csv

Prints one CSV row per epoch: epoch, success rate, mean final distance (m), wall seconds, then
the evaluation split as `pick_probe.py` splits this world's: targets on the table and their
success, targets more than 5 cm up and theirs, and the share of episodes that carried the object
(2 cm or more up for 10 or more steps).
"""

import argparse
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
import torch.nn as nn

torch.set_num_threads(1)
gym.register_envs(gymnasium_robotics)


class Norm:
    def __init__(self, n):
        self.s = np.zeros(n)
        self.ss = np.zeros(n)
        self.c = 0
        self.mean = np.zeros(n, np.float32)
        self.std = np.ones(n, np.float32)

    def update(self, x):
        x = x.reshape(-1, self.s.shape[0]).astype(np.float64)
        self.s += x.sum(0)
        self.ss += (x * x).sum(0)
        self.c += x.shape[0]
        self.mean = (self.s / self.c).astype(np.float32)
        var = np.maximum(self.ss / self.c - (self.s / self.c) ** 2, 1e-4)
        self.std = np.sqrt(var).astype(np.float32)

    def __call__(self, x):
        return np.clip((np.clip(x, -5, 5) - self.mean) / self.std, -5, 5)


def mlp(i, o):
    return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o))


class Actor(nn.Module):
    def __init__(self, i):
        super().__init__()
        self.body = nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU())
        self.mu = nn.Linear(256, 4)
        self.ls = nn.Linear(256, 4)

    def forward(self, x, deterministic=False):
        h = self.body(x)
        mu, ls = self.mu(h), self.ls(h).clamp(-20, 2)
        if deterministic:
            return torch.tanh(mu), None
        std = ls.exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (-0.5 * ((u - mu) / std) ** 2 - ls - 0.5 * np.log(2 * np.pi)).sum(-1)
        logp -= torch.log(1 - a * a + 1e-6).sum(-1)
        return a, logp


def reward(ag, g):
    return (np.linalg.norm(ag - g, axis=-1) < 0.05).astype(np.float32)


def limit_air_targets(fetch, air_max_m):
    """FetchPickAndPlace's goal draw with its air targets raised by U(0, air_max_m) instead of
    U(0, 0.45): the draws of gymnasium-robotics 1.4.2's `_sample_goal`, the bound changed."""
    assert fetch.has_object and fetch.target_in_the_air

    def sample_goal():
        goal = fetch.initial_gripper_xpos[:3] + fetch.np_random.uniform(
            -fetch.target_range, fetch.target_range, size=3
        )
        goal += fetch.target_offset
        goal[2] = fetch.height_offset
        if fetch.np_random.uniform() < 0.5:
            goal[2] += fetch.np_random.uniform(0, air_max_m)
        return goal.copy()

    fetch._sample_goal = sample_goal


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--minutes", type=float, default=25)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env", default="FetchPush-v4", help="FetchPush-v4 or FetchPickAndPlace-v4")
    p.add_argument(
        "--air-max-m",
        type=float,
        default=None,
        help="FetchPickAndPlace: raise air targets by U(0, this) m instead of the env's 0.45",
    )
    args = p.parse_args()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = gym.make(args.env)
    if args.air_max_m is not None:
        limit_air_targets(env.unwrapped, args.air_max_m)
    T = env.spec.max_episode_steps
    o, _ = env.reset(seed=args.seed)
    od, gd = o["observation"].shape[0], 3
    onorm, gnorm = Norm(od), Norm(gd)
    actor = Actor(od + gd)
    q1, q2 = mlp(od + gd + 4, 1), mlp(od + gd + 4, 1)
    t1, t2 = mlp(od + gd + 4, 1), mlp(od + gd + 4, 1)
    t1.load_state_dict(q1.state_dict())
    t2.load_state_dict(q2.state_dict())
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-3)
    opt_q = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=1e-3)
    gamma, alpha = 0.98, 0.2
    buf = {k: [] for k in ("o", "ag", "g", "a")}

    def inp(obs, g, ag):
        # As this project's Flat networks: [observation, g - ag], goals normalised first.
        return torch.as_tensor(np.concatenate([onorm(obs), gnorm(g) - gnorm(ag)], -1), dtype=torch.float32)

    def episode(deterministic):
        o, _ = env.reset(seed=int(rng.integers(1 << 31)))
        obs, ag, g = [o["observation"]], [o["achieved_goal"]], o["desired_goal"]
        acts = []
        for _ in range(T):
            with torch.no_grad():
                a, _ = actor(inp(obs[-1], g, ag[-1])[None], deterministic)
            a = a[0].numpy()
            o, _, _, _, _ = env.step(a)
            obs.append(o["observation"])
            ag.append(o["achieved_goal"])
            acts.append(a)
        return np.array(obs), np.array(ag), g, np.array(acts)

    updates = 0
    t0 = time.time()
    print(
        "epoch,success_rate,final_distance_m,wall_s,table_targets,table_success,"
        "air_targets,air_success,carried",
        flush=True,
    )
    epoch = 0
    while time.time() - t0 < args.minutes * 60:
        for _ in range(50):
            for _ in range(2):
                obs, ag, g, acts = episode(False)
                buf["o"].append(obs)
                buf["ag"].append(ag)
                buf["g"].append(g)
                buf["a"].append(acts)
                onorm.update(obs)
                gnorm.update(np.concatenate([ag, g[None]]))
            n_ep = len(buf["o"])
            for _ in range(40):
                e = rng.integers(n_ep, size=256)
                t = rng.integers(T, size=256)
                O = np.stack([buf["o"][i] for i in e])
                AG = np.stack([buf["ag"][i] for i in e])
                G = np.stack([buf["g"][i] for i in e])
                A = np.stack([buf["a"][i] for i in e])
                her = rng.random(256) < 0.8
                fut = t + 1 + (rng.random(256) * (T - t)).astype(int)
                G = G.copy()
                G[her] = AG[her, fut[her]]
                r = torch.as_tensor(reward(AG[np.arange(256), t + 1], G))
                o_t = O[np.arange(256), t]
                o_n = O[np.arange(256), t + 1]
                a_t = torch.as_tensor(A[np.arange(256), t])
                x = inp(o_t, G, AG[np.arange(256), t])
                xn = inp(o_n, G, AG[np.arange(256), t + 1])
                with torch.no_grad():
                    an, lpn = actor(xn)
                    qn = torch.min(t1(torch.cat([xn, an], -1)), t2(torch.cat([xn, an], -1)))[:, 0]
                    y = r + gamma * (qn - alpha * lpn)
                xa = torch.cat([x, a_t], -1)
                lq = ((q1(xa)[:, 0] - y) ** 2).mean() + ((q2(xa)[:, 0] - y) ** 2).mean()
                opt_q.zero_grad()
                lq.backward()
                opt_q.step()
                ap, lp = actor(x)
                xp = torch.cat([x, ap], -1)
                la = (alpha * lp - torch.min(q1(xp), q2(xp))[:, 0]).mean()
                opt_a.zero_grad()
                la.backward()
                opt_a.step()
                updates += 1
                if updates % 2 == 0:
                    with torch.no_grad():
                        for t_, q_ in ((t1, q1), (t2, q2)):
                            for pt, pq in zip(t_.parameters(), q_.parameters()):
                                pt.mul_(0.95).add_(0.05 * pq)
        succ, dist, table, air, carried = [], [], [], [], []
        rest_z = env.unwrapped.height_offset
        for _ in range(20):
            obs, ag, g, _ = episode(True)
            d = np.linalg.norm(ag[-1] - g)
            succ.append(d < 0.05)
            dist.append(d)
            # As pick_probe.py splits this world's runs: a target on the table, or raised by
            # more than 5 cm; carried = the object 2 cm or more up for 10 or more steps.
            lift = g[2] - rest_z
            if lift < 1e-6:
                table.append(d < 0.05)
            elif lift > 0.05:
                air.append(d < 0.05)
            carried.append(np.sum(ag[1:, 2] >= rest_z + 0.02) >= 10)
        rate = lambda v: f"{np.mean(v):.3f}" if v else "nan"
        print(
            f"{epoch},{np.mean(succ):.3f},{np.mean(dist):.4f},{time.time() - t0:.0f},"
            f"{len(table)},{rate(table)},{len(air)},{rate(air)},{np.mean(carried):.3f}",
            flush=True,
        )
        epoch += 1


if __name__ == "__main__":
    main()
