"""Start-up cost: ``import`` + ``gymnasium.make`` + ``reset`` + the first ``step``, each in a
fresh process, for F1Lap-v0 with warm caches and with none (a new, empty cache folder),
side by side with ``HalfCheetah-v5`` and ``Pendulum-v1`` measured in the same run (the
cases interleaved, so that a busy machine slows them alike).

For each case it prints the median over ``--repeats`` processes of each phase [s], the total
and its ratio to HalfCheetah-v5's, and for F1Lap the step rate over the first
``--steps`` steps after the first (is it stepping at full speed?). Then, in this process,
``gymnasium.utils.performance.benchmark_init``: makes per second once the first make is done.

    python benchmarks/startup.py [--repeats 3] [--steps 2000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import gymnasium as gym
if {f1lap}:
    import f1_env
t1 = time.perf_counter()
env = gym.make({env_id!r})
t2 = time.perf_counter()
env.reset(seed=0)
t3 = time.perf_counter()
env.step(env.action_space.sample())
t4 = time.perf_counter()
rate = None
if {steps}:
    n, t = 0, time.perf_counter()
    for _ in range({steps}):
        _, _, term, trunc, _ = env.step(env.action_space.sample() * 0.0)
        n += 1
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t)
backend = getattr(env.unwrapped, "step_backend", None)
print(json.dumps(dict(import_s=t1 - t0, make_s=t2 - t1, reset_s=t3 - t2, step_s=t4 - t3,
                      total_s=t4 - t0, steps_per_s=rate, backend=backend)))
"""

PHASES = ("import_s", "make_s", "reset_s", "step_s", "total_s")


def run_case(env_id: str, f1lap: bool, steps: int, env: dict) -> dict:
    code = CHILD.format(env_id=env_id, f1lap=f1lap, steps=steps if f1lap else 0)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        raise SystemExit(f"{env_id}: the child process failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args(argv)

    base = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cases = {
        "HalfCheetah-v5": ("HalfCheetah-v5", False),
        "Pendulum-v1": ("Pendulum-v1", False),
        "F1Lap-v0 warm": ("F1Lap-v0", True),
        "F1Lap-v0 cold": ("F1Lap-v0", True),
    }
    results: dict[str, list[dict]] = {name: [] for name in cases}
    run_case("F1Lap-v0", True, 0, base)  # the warm caches: filled once before timing
    for _ in range(args.repeats):
        for name, (env_id, f1lap) in cases.items():
            env = dict(base)
            with tempfile.TemporaryDirectory(prefix="f1lap-cold-") as cold:
                if name.endswith("cold"):
                    env["F1LAP_CACHE_DIR"] = cold  # every F1Lap cache empty: store, Numba, JAX
                    env.pop("JAX_COMPILATION_CACHE_DIR", None)
                results[name].append(run_case(env_id, f1lap, args.steps, env))

    ref = statistics.median(r["total_s"] for r in results["HalfCheetah-v5"])
    print(f"median of {args.repeats} fresh processes [s]")
    print(f"{'case':16s}" + "".join(f"{p[:-2]:>9s}" for p in PHASES) + "  x HalfCheetah  steps/s")
    for name, rows in results.items():
        med = {p: statistics.median(r[p] for r in rows) for p in PHASES}
        rate = [r["steps_per_s"] for r in rows if r["steps_per_s"]]
        rate_text = f"{statistics.median(rate):8.0f} ({rows[0]['backend']})" if rate else ""
        print(
            f"{name:16s}"
            + "".join(f"{med[p]:9.3f}" for p in PHASES)
            + f"  {med['total_s'] / ref:12.2f}  {rate_text}"
        )

    import gymnasium as gym
    from gymnasium.utils.performance import benchmark_init

    import f1_env  # noqa: F401

    gym.make("F1Lap-v0").close()
    rate = benchmark_init(lambda: gym.make("F1Lap-v0"), target_duration=3)
    print(f"benchmark_init (this process, after the first make): {rate:.1f} makes/s")
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, {Path.cwd()}")


if __name__ == "__main__":
    main()
