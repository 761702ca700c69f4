"""JAX PPO training throughput on whatever devices exist: CPU here, GPUs or several processes
where there are.

    .venv/bin/python benchmarks/device_training.py                      # this process's devices
    .venv/bin/python benchmarks/device_training.py --num-envs 4096 16384 --calls 5
    # two processes, one core each (jax.distributed over Gloo), the env batch split between them:
    taskset -c 0 .venv/bin/python benchmarks/device_training.py --coordinator-address \\
        127.0.0.1:12355 --num-processes 2 --process-id 0 &
    taskset -c 1 .venv/bin/python benchmarks/device_training.py --coordinator-address \\
        127.0.0.1:12355 --num-processes 2 --process-id 1

For each ``--num-envs`` it builds ``train.py --backend jax``'s PPO (``agents/configs/ppo.yaml``
on ``seed_sector``, the batch laid over every device of every process as a run lays it,
:func:`agents.jaxrl.ppo.shard_envs`), compiles one chunk of updates and times ``--calls``
more. Prints the devices, then per batch size the compile time, the env-steps/s of the whole
training (rollouts and updates, all processes together) and per device. A benchmark: it
asserts nothing. Process 0 prints; the others only take part.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rate(num_envs: int, calls: int) -> tuple[float, float]:
    """(compile + first call [s], env-steps/s over ``calls`` chunks) at ``num_envs``."""
    import jax

    from agents.jaxrl import ppo as ppo_jax
    from agents.jaxrl import run as jax_run
    from f1_env.envs import core
    from f1_env.track import builtin as tracks

    cfg, env_kwargs, _ = jax_run.load_config(ROOT / "agents" / "configs/ppo.yaml")
    cfg = dataclasses.replace(cfg, num_envs=num_envs)
    cfg.check()
    params = core.make_params(tracks.get("seed_sector"), **env_kwargs)
    total_updates = cfg.updates_per_call * (calls + 1)
    init = ppo_jax.make_init(cfg, params, total_updates)
    chunk = ppo_jax.make_train_chunk(cfg, params, total_updates, 1)
    state = ppo_jax.shard_envs(init(jax.vmap(jax.random.PRNGKey)(jax.numpy.arange(1))))
    t0 = time.perf_counter()
    state, m = chunk(state)
    jax.block_until_ready(m)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(calls):
        state, m = chunk(state)
    jax.block_until_ready(m)
    steps = calls * cfg.updates_per_call * cfg.env_steps_per_update
    return compile_s, steps / (time.perf_counter() - t0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sizes_help = "batch sizes (default: 256 1024 on a CPU, 4096 16384 65536 else)"
    parser.add_argument("--num-envs", type=int, nargs="+", default=None, help=sizes_help)
    parser.add_argument("--calls", type=int, default=2, help="timed chunks per batch size")
    parser.add_argument("--coordinator-address", default=None)
    parser.add_argument("--num-processes", type=int, default=None)
    parser.add_argument("--process-id", type=int, default=None)
    args = parser.parse_args(argv)
    from agents.jaxrl import distributed

    if distributed.wanted(args.coordinator_address, args.num_processes):
        distributed.initialize(args.coordinator_address, args.num_processes, args.process_id)
    import jax

    devices = jax.devices()
    platform = devices[0].platform
    sizes = args.num_envs or ([256, 1024] if platform == "cpu" else [4096, 16384, 65536])
    talk = distributed.writer()
    if talk:
        kinds = sorted({d.device_kind for d in devices})
        print(f"jax {jax.__version__}: {len(devices)} {platform} device(s) ({', '.join(kinds)}) "
              f"in {jax.process_count()} process(es)", flush=True)  # fmt: skip
        print(f"{'envs':>8s} {'compile [s]':>12s} {'env-steps/s':>14s} {'per device':>12s}")
    for n in sizes:
        compile_s, r = rate(n, args.calls)
        if talk:
            print(f"{n:8d} {compile_s:12.1f} {r:14,.0f} {r / len(devices):12,.0f}", flush=True)


if __name__ == "__main__":
    main()
