"""PPO training throughput: ``train.py --backend jax`` against ``--backend sb3``, side by side.

    .venv/bin/python benchmarks/train_throughput.py [--sb3-steps 16384] [--jax-calls 2]

Prints env-steps/s of whole PPO training (rollouts and updates) on ``seed_sector``:

* SB3 PPO on ``F1LapSB3VecEnv`` with the hyperparameters ``train.py`` uses
  (``agents/configs/sb3.yaml``: 8 envs, 256x256 networks), torch on 1 thread;
* SB3 PPO on ``F1LapSB3VecEnv`` with the JAX config's 64x64 networks (same sizes, to separate
  the network cost from the loop's);
* the JAX loop with ``agents/configs/ppo.yaml`` (1 024 envs, 64x64), one seed and, with
  ``--seeds N``, N seeds in one program;

and the ratios against the first SB3 row, measured in the same run. Compile time and a
warm-up are excluded from every rate.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def sb3_rate(steps: int, net_arch=None) -> float:
    import torch
    from stable_baselines3 import PPO

    from agents.sb3 import training
    from f1_env.envs.sb3 import F1LapSB3VecEnv

    torch.set_num_threads(1)
    cfg = training.load_hyperparams(ROOT / "agents" / "configs/sb3.yaml", "ppo")
    kwargs = cfg.sb3_kwargs()
    if net_arch is not None:
        kwargs["policy_kwargs"] = dict(kwargs.get("policy_kwargs", {}), net_arch=net_arch)
    kwargs["n_steps"] = min(kwargs.get("n_steps", 2048), steps // cfg.n_envs)
    kwargs["batch_size"] = min(kwargs.get("batch_size", 64), kwargs["n_steps"] * cfg.n_envs)
    venv = F1LapSB3VecEnv(cfg.n_envs, seed=0, track="seed_sector", **cfg.env_kwargs)
    model = PPO(env=venv, seed=0, device="cpu", verbose=0, **kwargs)
    model.learn(kwargs["n_steps"] * cfg.n_envs)  # warm-up: compiles the env, first update
    start, t0 = model.num_timesteps, time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = (model.num_timesteps - start) / (time.perf_counter() - t0)
    venv.close()
    return rate


def jax_rate(calls: int, seeds: int = 1) -> float:
    import jax

    from agents.jaxrl import ppo as ppo_jax
    from agents.jaxrl import run as jax_run
    from f1_env.envs import core
    from f1_env.track import builtin as tracks

    cfg, env_kwargs, _ = jax_run.load_config(ROOT / "agents" / "configs/ppo.yaml")
    params = core.make_params(tracks.get("seed_sector"), **env_kwargs)
    total_updates = cfg.updates_per_call * (calls + 1)
    init = ppo_jax.make_init(cfg, params, total_updates)
    chunk = ppo_jax.make_train_chunk(cfg, params, total_updates, seeds)
    state = init(jax.vmap(jax.random.PRNGKey)(jax.numpy.arange(seeds)))
    state, m = chunk(state)  # compile + first call
    jax.block_until_ready(m)
    t0 = time.perf_counter()
    for _ in range(calls):
        state, m = chunk(state)
    jax.block_until_ready(m)
    return calls * cfg.updates_per_call * cfg.batch_size * seeds / (time.perf_counter() - t0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sb3-steps", type=int, default=16384)
    parser.add_argument("--jax-calls", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    import jax

    rows = []
    base = sb3_rate(args.sb3_steps)
    rows.append(("SB3 PPO, F1LapSB3VecEnv, configs/sb3.yaml (8 envs, 256x256)", base))
    rows.append(
        (
            "SB3 PPO, F1LapSB3VecEnv, 8 envs, 64x64",
            sb3_rate(args.sb3_steps, dict(pi=[64, 64], vf=[64, 64])),
        )
    )
    rows.append(("JAX PPO, configs/ppo.yaml (1 024 envs, 64x64), 1 seed", jax_rate(args.jax_calls)))
    if args.seeds > 1:
        rows.append(
            (
                f"JAX PPO, configs/ppo.yaml, {args.seeds} seeds in one program (all seeds)",
                jax_rate(args.jax_calls, args.seeds),
            )
        )
    print(
        f"PPO training throughput on seed_sector ({jax.devices()[0].platform}, "
        f"jax {jax.__version__})"
    )
    print(f"{'':70s} {'env-steps/s':>12s} {'x SB3':>8s}")
    for name, rate in rows:
        print(f"{name:70s} {rate:12,.0f} {rate / base:8.1f}")


if __name__ == "__main__":
    main()
