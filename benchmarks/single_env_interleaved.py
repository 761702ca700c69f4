"""One env's step against HalfCheetah-v5, timed interleaved in one process.

    python benchmarks/single_env_interleaved.py [ROUNDS]     # about a minute with 60 rounds

Each round times 200 calls of each of these, one after the other, and the best round of
each is printed (this machine's speed changes over seconds; interleaving gives every
measure the same spread of it):

* a trivial jitted call with the step's buffers (the per-call floor);
* the jitted packed step of ``seed_sector`` as traced, and rewritten by
  :func:`f1_env.accel.few_kernels` (``np.asarray`` of the output, as ``env.step``
  does);
* the rewritten step's parts: the next state alone, and with the observation (the rest of
  the full step is the reward and the info), which says what each costs;
* ``env.step`` of ``gymnasium.make("F1Lap-v0")``, and of the same env built with its step as
  traced (without ``few_kernels``), with a fixed action (no resets);
* ``env.step`` of ``gymnasium.make("HalfCheetah-v5")`` with a zero action.

A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import sys
import time

import gymnasium as gym
import jax
import numpy as np

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.accel import few_kernels
from f1_env.envs import core, gym_env, packed
from f1_env.track import builtin as tracks
from f1_env.util import jax_runtime

CALLS = 200


def stepper(env, action):
    def step():
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    return step


def main(rounds: int = 60) -> None:
    jax_runtime.run_inline()  # inline CPU dispatch, as F1LapEnv() sets it
    params = core.make_params(tracks.get("seed_sector"))
    flat = packed.Flat(params)
    _, state = core.reset(jax.random.PRNGKey(0), params)
    s = np.asarray(flat.pack(state))
    a = np.asarray([0.0, 0.5, -1.0], np.float32)
    one = packed.one_env_params(params)
    fn = packed.packed_step(one, flat)

    def next_state(state_vec, action):
        _, state, *_ = core.step(None, flat.unpack(state_vec), action, one)
        return flat.pack(state)

    def obs_and_state(state_vec, action):
        obs, state, *_ = core.step(None, flat.unpack(state_vec), action, one)
        return jax.numpy.concatenate([obs, flat.pack(state)])

    jitted = {
        "trivial jitted call (the floor)": jax.jit(lambda s, a: s.sum() + a),
        "jitted step as traced": jax.jit(fn),
        "jitted step, few_kernels": jax.jit(few_kernels(fn)),
        "  its next state alone": jax.jit(few_kernels(next_state)),
        "  its observation and next state": jax.jit(few_kernels(obs_and_state)),
    }
    runs = {name: (lambda f=f: np.asarray(f(s, a))) for name, f in jitted.items()}

    f1 = gym.make("F1Lap-v0")
    rewrite, gym_env.few_kernels = gym_env.few_kernels, lambda fn: fn
    try:
        f1_traced = gym.make("F1Lap-v0")
    finally:
        gym_env.few_kernels = rewrite
    cheetah = gym.make("HalfCheetah-v5")
    for env in (f1, f1_traced, cheetah):
        env.reset(seed=0)
    runs["F1Lap-v0 env.step"] = stepper(f1, a)
    runs["F1Lap-v0 env.step, as traced"] = stepper(f1_traced, a)
    runs["HalfCheetah-v5 env.step"] = stepper(cheetah, np.zeros(cheetah.action_space.shape))
    for run in runs.values():  # compiles
        run()

    best = dict.fromkeys(runs, float("inf"))
    for _ in range(rounds):
        for name, run in runs.items():
            t0 = time.perf_counter()
            for _ in range(CALLS):
                run()
            best[name] = min(best[name], (time.perf_counter() - t0) / CALLS * 1e6)
    print(f"best of {rounds} interleaved rounds of {CALLS} calls")
    for name, us in best.items():
        print(f"  {name:<36} {us:8.1f} us  {1e6 / us:9.0f} /s")
    cheetah_us = best["HalfCheetah-v5 env.step"]
    for name in ("F1Lap-v0 env.step", "F1Lap-v0 env.step, as traced"):
        print(f"  {name} / HalfCheetah-v5 (steps/s ratio)  {cheetah_us / best[name]:5.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 60)
