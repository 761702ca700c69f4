"""Throughput of F1Lap-v0 on this machine, against Gymnasium's own environments.

    python benchmarks/throughput.py            # about 4.5 minutes on 2 idle cores
    python benchmarks/throughput.py --quick    # about 1.5 minutes (mostly JAX compiles)

Prints one table:

* single-env ``env.step`` steps/s (random actions, reset when an episode ends) for F1Lap-v0
  (its step one Numba kernel compiled from the jaxpr, :mod:`f1_env.accel.jaxpr_numba`),
  F1Lap-v0 with ``step_backend="xla"`` (the step run by XLA), the same with its step as
  traced (without :mod:`f1_env.accel.xla_kernels`' rewrite),
  ``Pendulum-v1`` and ``HalfCheetah-v5``, all made with ``gymnasium.make`` and stepped by the
  same loop, the best of three interleaved rounds each; target: F1Lap-v0 at least as fast as
  HalfCheetah-v5; F1Lap-v0 again with JAX's
  asynchronous CPU dispatch (``F1LAP_CPU_ASYNC_DISPATCH=1``, in a child process), against
  the inline dispatch F1Lap sets (:mod:`f1_env.util.jax_runtime`); and the per-call floor, a
  trivial jitted call with the same buffers (``benchmarks/step_profile.py`` breaks the step
  down);
* batched F1Lap-v0 env-steps/s (``gymnasium.make_vec(..., vectorization_mode=
  "vector_entry_point")``, random actions, its default next-step autoreset) at N = 64, 1024,
  8192, the warm-up steps (the first compiles) excluded; target: >= 1 600 000 at N = 8192;
* the functional core alone at N = 8192 (``jit(vmap(core.step))`` inside one ``lax.scan``,
  no Python per step, on one core): what one core's XLA program does;
* stable-baselines3 PPO training throughput (torch on 1 thread, 8 envs, ``n_steps=256``)
  with :class:`f1_env.envs.sb3.F1LapSB3VecEnv` against ``DummyVecEnv`` of 8 single F1Lap-v0 envs,
  after a warm-up ``learn``.

A benchmark, not a test: it asserts nothing. Numbers depend on the load of the machine, so the
load average is printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.accel import fusion
from f1_env.envs import core, gym_env
from f1_env.physics import dynamics
from f1_env.track import builtin as tracks
from f1_env.util import jax_runtime

SINGLE_TARGET_ENV = "HalfCheetah-v5"
BATCH_SIZES = (64, 1024, 8192)
BATCH_TARGET = (8192, 1_600_000.0)  # (N, env-steps/s)
WARMUP_S = 0.5  # single env: stepping before the clock starts (and >= 2 episode ends)
BATCH_WARMUP_STEPS = 60  # batched: steps before the clock starts (the first compiles)


@dataclasses.dataclass(frozen=True)
class Budget:
    """How long each measurement runs."""

    single_s: float  # wall time of stepping per single env and round
    single_rounds: int  # interleaved rounds of the single envs
    batch_s: float  # wall time of stepping per batch size
    core_steps: int  # scan length of the functional-core run
    ppo_warmup_steps: int  # timesteps of the warm-up learn (compiles, allocates)
    ppo_steps: int  # timesteps of the timed learn


FULL = Budget(
    single_s=3.0,
    single_rounds=3,
    batch_s=3.0,
    core_steps=200,
    ppo_warmup_steps=2048,
    ppo_steps=10_240,
)
QUICK = Budget(
    single_s=1.0, single_rounds=1, batch_s=1.0, core_steps=50, ppo_warmup_steps=2048, ppo_steps=4096
)


def make_env(env_id: str) -> gym.Env:
    """``gymnasium.make(env_id)``; HalfCheetah-v5 from its model without ``settotalmass``.

    MuJoCo has deprecated that compiler attribute of Gymnasium's ``half_cheetah.xml`` and logs a
    warning for it on every load (into ``MUJOCO_LOG.TXT`` in the working directory). The same
    model is compiled without it and given the same total mass as MuJoCo advises, with
    ``mj_setTotalmass`` and ``mj_setConst``: masses, inertias and steps are identical.
    """
    if env_id != "HalfCheetah-v5":
        return gym.make(env_id)
    import mujoco
    from gymnasium.envs.mujoco import half_cheetah_v5

    xml = (Path(half_cheetah_v5.__file__).parent / "assets" / "half_cheetah.xml").read_text()
    found = re.search(r'settotalmass="([^"]+)"', xml)
    if found is None:
        return gym.make(env_id)
    total_mass_kg = float(found.group(1))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "half_cheetah.xml"
        path.write_text(re.sub(r'\s+settotalmass="[^"]*"', "", xml))
        env = gym.make(env_id, xml_file=str(path))
    model, data = env.unwrapped.model, env.unwrapped.data
    mujoco.mj_setTotalmass(model, total_mass_kg)
    mujoco.mj_setConst(model, data)
    return env


def single_env_rate(env_id: str, seconds: float, seed: int = 0, **kwargs) -> float:
    """env.step calls per second of one ``make_env(env_id)`` env, random actions."""
    env = make_env(env_id) if not kwargs else gym.make(env_id, **kwargs)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(4096)]
    # Warm-up: the first F1Lap step compiles, and the first episode end compiles the eager
    # ops that read the final state; run past both before the clock starts.
    env.reset(seed=seed)
    ends, k, t0 = 0, 0, time.perf_counter()
    while (ends < 2 or time.perf_counter() - t0 < WARMUP_S) and time.perf_counter() - t0 < 30:
        _, _, term, trunc, _ = env.step(actions[k % len(actions)])
        k += 1
        if term or trunc:
            ends += 1
            env.reset()
    env.reset(seed=seed)
    steps, t0 = 0, time.perf_counter()
    while True:
        _, _, term, trunc, _ = env.step(actions[steps % len(actions)])
        steps += 1
        if term or trunc:
            env.reset()
        if steps % 64 == 0 and time.perf_counter() - t0 >= seconds:
            break
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


XLA_STEP = "F1Lap-v0, step_backend='xla'"
AS_TRACED = "F1Lap-v0, step_backend='xla', its step as traced (no few_kernels)"


def xla_single_env_rate(seconds: float) -> float:
    """``single_env_rate("F1Lap-v0")`` with its step run by XLA (the few-kernels program)
    instead of the default Numba kernel (:mod:`f1_env.accel.jaxpr_numba`)."""
    return single_env_rate("F1Lap-v0", seconds, step_backend="xla")


def as_traced_single_env_rate(seconds: float) -> float:
    """``xla_single_env_rate`` with the env's jitted step built from the program as
    traced, without :func:`f1_env.accel.few_kernels`: what the rewrite gains."""
    rewrite, gym_env.few_kernels = gym_env.few_kernels, lambda fn: fn
    kept = gym_env.programs.executable
    # Kept apart from the rewritten step that the store holds under the name "step".
    gym_env.programs.executable = lambda name, *args: kept(
        f"{name} as traced" if name == "step" else name, *args
    )
    try:
        return xla_single_env_rate(seconds)
    finally:
        gym_env.few_kernels, gym_env.programs.executable = rewrite, kept


def async_single_env_rate(seconds: float) -> float:
    """``xla_single_env_rate`` in a child interpreter with JAX's asynchronous CPU
    dispatch kept (``F1LAP_CPU_ASYNC_DISPATCH=1``; :mod:`f1_env.util.jax_runtime`): the mode
    is fixed when JAX starts, so it needs a process of its own."""
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import throughput; "
        "print(throughput.xla_single_env_rate(float(sys.argv[2])))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(Path(__file__).parent), str(seconds)],
        env={**os.environ, jax_runtime.ENV_VAR: "1"},
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def floor_rate(seconds: float) -> float:
    """Calls per second of a trivial jitted function with the single env's buffers (a
    24-float state and a 3-float action in, their host copy out): the per-call floor of
    any one jitted step on this machine."""
    state, action = np.zeros(24, np.float32), np.zeros(3, np.float32)
    fn = jax.jit(lambda s, a: s.sum() + a)
    np.asarray(fn(state, action))
    calls, t0 = 0, time.perf_counter()
    while True:
        np.asarray(fn(state, action))
        calls += 1
        if calls % 64 == 0 and time.perf_counter() - t0 >= seconds:
            break
    return calls / (time.perf_counter() - t0)


def batched_rate(num_envs: int, seconds: float, seed: int = 0) -> tuple[float, float]:
    """(env-steps/s, episodes ended per step) of the batched F1Lap-v0, random actions."""
    venv = gym.make_vec("F1Lap-v0", num_envs=num_envs, vectorization_mode="vector_entry_point")
    actions = np.random.default_rng(seed).uniform(-1, 1, (16, num_envs, 3)).astype(np.float32)
    venv.reset(seed=seed)
    # Warm-up: the first step compiles; random-action episodes start ending after some 30
    # steps, so time the steady state, resets included.
    for k in range(BATCH_WARMUP_STEPS):
        venv.step(actions[k % len(actions)])
    steps, ended, t0 = 0, 0, time.perf_counter()
    while True:
        _, _, term, trunc, _ = venv.step(actions[steps % len(actions)])
        ended += int(np.count_nonzero(term | trunc))
        steps += 1
        if time.perf_counter() - t0 >= seconds:
            break
    rate = steps * num_envs / (time.perf_counter() - t0)
    venv.close()
    return rate, ended / steps


def core_rate(num_envs: int, steps: int, seed: int = 0) -> float:
    """env-steps/s of ``vmap(core.step)`` in one jitted ``lax.scan`` (no autoreset, no Python
    per step; ended episodes keep stepping from their last state), every output of the step
    (observation, reward, flags, info and state) summed so that XLA computes all of it."""
    params = core.make_params(tracks.get("seed_sector"))
    keys = jax.random.split(jax.random.PRNGKey(seed), num_envs)

    @jax.jit
    def run(keys, actions, one):
        _, state = jax.vmap(core.reset, in_axes=(0, None))(keys, params)

        step = jax.vmap(lambda s, a: core.step(None, s, a, params))
        stepped = fusion.computed_once(step, (dynamics.ROS2_STAGE,))  # as the batched env's

        def body(state, a):
            # Every output is read (the env returns them all): XLA would drop what is not.
            out = stepped(state, a, one)
            return out[1], sum(jnp.sum(x) for x in jax.tree_util.tree_leaves(out))

        return jax.lax.scan(body, state, actions)[1].sum()

    actions = jax.random.uniform(
        jax.random.PRNGKey(seed + 1), (steps, num_envs, 3), minval=-1.0, maxval=1.0
    )
    run(keys, actions, fusion.ONE).block_until_ready()  # compile
    t0 = time.perf_counter()
    run(keys, actions, fusion.ONE).block_until_ready()
    return steps * num_envs / (time.perf_counter() - t0)


def ppo_rate(make_venv, warmup_steps: int, steps: int) -> float:
    """PPO training timesteps/s (rollouts and updates) after a warm-up learn."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    venv = make_venv()
    model = PPO("MlpPolicy", venv, n_steps=256, seed=0, device="cpu", verbose=0)
    model.learn(warmup_steps)
    start, t0 = model.num_timesteps, time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = (model.num_timesteps - start) / (time.perf_counter() - t0)
    venv.close()
    return rate


def sb3_batched_venv():
    from f1_env.envs.sb3 import F1LapSB3VecEnv

    return F1LapSB3VecEnv(num_envs=8, seed=0)


def sb3_dummy_venv():
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: Monitor(gym.make("F1Lap-v0")) for _ in range(8)])


def machine() -> str:
    import stable_baselines3
    import torch

    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, load avg "
        f"{load} | python {platform.python_version()}, jax {jax.__version__} "
        f"({jax.default_backend()}), gymnasium {gym.__version__}, sb3 "
        f"{stable_baselines3.__version__}, torch {torch.__version__} (1 thread for PPO)"
    )


def fmt(x: float) -> str:
    return f"{x:,.0f}".replace(",", " ") if x >= 100 else f"{x:.2f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter measurements (the compiles stay)")
    args = ap.parse_args(argv)
    budget = QUICK if args.quick else FULL
    warnings.filterwarnings("ignore", message=".*NumPy array is not writable.*")
    t_start = time.perf_counter()
    jax_runtime.run_inline()  # as F1LapEnv() does; machine() starts JAX's backend
    print(machine(), flush=True)

    rows: list[tuple[str, str, str, str]] = []  # (measure, value, target, status)

    # The single envs in interleaved rounds, the best round of each: the machine's load
    # changes over a run and each env sees the same spread of it.
    single: dict[str, float] = {}
    names = ("F1Lap-v0", XLA_STEP, AS_TRACED, "Pendulum-v1", SINGLE_TARGET_ENV)
    for _ in range(budget.single_rounds):
        for name in names:
            if name == AS_TRACED:
                rate = as_traced_single_env_rate(budget.single_s)
            elif name == XLA_STEP:
                rate = xla_single_env_rate(budget.single_s)
            else:
                rate = single_env_rate(name, budget.single_s)
            single[name] = max(single.get(name, 0.0), rate)
    for name in names:
        rows.append((f"single env  {name}  env.step/s", fmt(single[name]), "", ""))
        print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)
    rate = async_single_env_rate(budget.single_s)
    rows.append(
        ("single env  F1Lap-v0 (xla), JAX's async CPU dispatch  env.step/s", fmt(rate), "", "")
    )
    print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)
    floor = floor_rate(budget.single_s)
    rows.append(("trivial jitted call (the per-call floor)  calls/s", fmt(floor), "", ""))
    print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)
    ratio = single["F1Lap-v0"] / single[SINGLE_TARGET_ENV]
    rows.append(
        (
            f"single env  F1Lap-v0 / {SINGLE_TARGET_ENV}",
            f"{ratio:.2f}",
            ">= 1",
            "ok" if ratio >= 1 else "MISS",
        )
    )

    for n in BATCH_SIZES:
        rate, ended = batched_rate(n, budget.batch_s)
        target = f">= {fmt(BATCH_TARGET[1])}" if n == BATCH_TARGET[0] else ""
        status = ("ok" if rate >= BATCH_TARGET[1] else "MISS") if target else ""
        rows.append(
            (
                f"batched F1Lap-v0  N={n}  env-steps/s ({ended:.1f} resets/step)",
                fmt(rate),
                target,
                status,
            )
        )
        print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)

    n = BATCH_TARGET[0]
    rate = core_rate(n, budget.core_steps)
    rows.append((f"core only  jit(vmap(step)) in lax.scan  N={n}", fmt(rate), "", ""))
    print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)

    ppo = {}
    for name, make in (
        ("F1LapSB3VecEnv(8)", sb3_batched_venv),
        ("DummyVecEnv(8 x F1Lap-v0)", sb3_dummy_venv),
    ):
        ppo[name] = ppo_rate(make, budget.ppo_warmup_steps, budget.ppo_steps)
        rows.append((f"PPO n_steps=256  {name}  timesteps/s", fmt(ppo[name]), "", ""))
        print(f"  {rows[-1][0]}: {rows[-1][1]}", flush=True)
    a, b = ppo.values()
    rows.append(("PPO  F1LapSB3VecEnv / DummyVecEnv", f"{a / b:.2f}", "", ""))

    w = [
        max(len(r[i]) for r in rows + [("measure", "value", "target", "status")]) for i in range(4)
    ]
    print()
    print(f"{'measure':<{w[0]}}  {'value':>{w[1]}}  {'target':<{w[2]}}  status")
    print("-" * (sum(w) + 12))
    for m, v, t, s in rows:
        print(f"{m:<{w[0]}}  {v:>{w[1]}}  {t:<{w[2]}}  {s}")
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\n{time.perf_counter() - t_start:.0f} s; load avg at the end {load}")


if __name__ == "__main__":
    main()
