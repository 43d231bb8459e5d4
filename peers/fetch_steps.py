#!/usr/bin/env python3
"""The project's MuJoCo peer: how fast the Fetch environment a user would otherwise pick steps,
on one thread, for comparison with `autotelic bench world`.

What it measures (each figure the median of --repeats runs)
  fetch_env_step     env_steps/s: gym.make("FetchPickAndPlace-v4") with its default wrappers
                     (TimeLimit of 50 steps), random actions from env.action_space.sample(),
                     env.reset() whenever the episode is truncated (every 50 steps); the
                     resets are inside the timed loop, as in training.
  fetch_env_reset    resets/s: env.reset() alone.
  mj_step_py         mj_steps/s: mujoco.mj_step(model, data) in a Python loop on the env's
                     own model and data (one substep of 2 ms per call; one control step is
                     n_substeps = 20 of them), from the state after a reset and one zero
                     action. That action matters: right after a reset the gripper's mocap
                     target sits at the world origin and the arm is dragged towards it, which
                     makes the substeps unrepresentatively slow.
  mj_step_py_nstep   mj_steps/s: mujoco.mj_step(model, data, nstep=n_substeps), the physics
                     of one env.step in a single call.
'#' lines give the versions, the model's sizes and every run.

Command line
  python peers/fetch_steps.py [--env FetchPickAndPlace-v4] [--steps 5000] [--mjsteps 50000]
      [--repeats 3] [--seed 0]
"""
import argparse
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np

from common import report


def make(env_id, seed):
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def env_steps(env_id, n, seed):
    """Control steps per second with random actions and the env's own resets; the number
    of resets done."""
    env = make(env_id, seed)
    for _ in range(100):  # warm-up: two episodes
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    env.reset()
    resets = 0
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
            resets += 1
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate, resets


def env_resets(env_id, n, seed):
    env = make(env_id, seed)
    for _ in range(20):
        env.reset()
    start = time.perf_counter()
    for _ in range(n):
        env.reset()
    rate = n / (time.perf_counter() - start)
    env.close()
    return rate


def physics_state(env_id, seed):
    """The env, its model and data, and the full integration state (physics, controls and
    mocap) after a reset and one zero action."""
    env = make(env_id, seed)
    env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
    model, data = env.unwrapped.model, env.unwrapped.data
    what = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, what))
    mujoco.mj_getState(model, data, state, what)
    return env, model, data, state, what


def raw_steps(env_id, n, seed, nstep):
    """mj_step substeps per second, `nstep` substeps a call, from the saved state."""
    env, model, data, state, what = physics_state(env_id, seed)
    for _ in range(max(1, 200 // nstep)):
        mujoco.mj_step(model, data, nstep=nstep)
    mujoco.mj_setState(model, data, state, what)
    calls = n // nstep
    start = time.perf_counter()
    if nstep == 1:
        for _ in range(calls):
            mujoco.mj_step(model, data)
    else:
        for _ in range(calls):
            mujoco.mj_step(model, data, nstep=nstep)
    rate = calls * nstep / (time.perf_counter() - start)
    contacts = data.ncon
    env.close()
    return rate, contacts


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="FetchPickAndPlace-v4")
    ap.add_argument("--steps", type=int, default=5000, help="env steps per run")
    ap.add_argument("--mjsteps", type=int, default=50000, help="raw mj_step substeps per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    gym.register_envs(gymnasium_robotics)
    env = make(args.env, args.seed)
    u = env.unwrapped
    print(f"# versions: gymnasium_robotics={gymnasium_robotics.__version__} "
          f"gymnasium={gym.__version__} mujoco={mujoco.__version__} numpy={np.__version__} "
          f"python={sys.version.split()[0]}")
    print(f"# env={args.env} class={type(u).__name__} n_substeps={u.n_substeps} "
          f"timestep={u.model.opt.timestep} dt={u.dt} "
          f"max_episode_steps={env.spec.max_episode_steps} nq={u.model.nq} nv={u.model.nv} "
          f"nu={u.model.nu} nbody={u.model.nbody} ngeom={u.model.ngeom}")
    n_substeps = u.n_substeps
    env.close()
    seeds = [args.seed + r for r in range(args.repeats)]

    results = [env_steps(args.env, args.steps, s) for s in seeds]
    print(f"#   fetch_env_step: {args.steps} steps/run, resets/run={[r for _, r in results]}")
    report("fetch_env_step", [rate for rate, _ in results], "env_steps/s")

    report("fetch_env_reset", [env_resets(args.env, 1000, s) for s in seeds], "resets/s")

    results = [raw_steps(args.env, args.mjsteps, s, 1) for s in seeds]
    print(f"#   mj_step_py: {args.mjsteps} mj_steps/run, contacts at the end="
          f"{[c for _, c in results]}")
    report("mj_step_py", [rate for rate, _ in results], "mj_steps/s")

    results = [raw_steps(args.env, args.mjsteps, s, n_substeps) for s in seeds]
    report("mj_step_py_nstep", [rate for rate, _ in results], "mj_steps/s")


if __name__ == "__main__":
    main()
