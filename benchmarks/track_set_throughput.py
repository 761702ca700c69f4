"""Batched stepping of different tracks against copies of one, on this machine.

    python benchmarks/track_set_throughput.py            # N = 1024 envs, about 3 minutes
    python benchmarks/track_set_throughput.py --n 256    # quicker

Three batches of N envs, stepped by the functional core alone (``jit(vmap(core.step))``
inside one ``lax.scan``, constant actions, no resets), measured side by side in one run:

* ``one track``: N envs on one procedural circuit, its params shared (``in_axes=None``);
* ``N copies``: the same circuit's params stacked N times (``core.make_params_set``);
* ``N tracks``: N different procedural circuits, one per env (``core.make_params_set``).

All circuits are on grids of one size (``random_track(seed, n_points=7001)``). Target: the N
different tracks within 10 % of N copies of one. Each timing is the best of 3 runs. A
benchmark, not a test: it asserts nothing; the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp

from f1_env.envs import core
from f1_env.track.procedural import random_track

N_POINTS = 7001
STEPS = 200


def _runner(params, n: int):
    axis = core.params_axis(params)
    step = jax.vmap(core.step, (None, 0, 0, axis))
    action = jnp.tile(jnp.array([0.0, 0.4, -1.0]), (n, 1))

    @jax.jit
    def run(state):
        def body(s, _):
            return step(None, s, action, params)[1], None

        return jax.lax.scan(body, state, None, length=STEPS)[0]

    keys = jax.random.split(jax.random.PRNGKey(0), n)
    _, state = jax.vmap(core.reset, (0, axis))(keys, params)
    jax.block_until_ready(run(state))  # compile
    return run, state


def _rate(run, state, n: int) -> float:
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(run(state))
        best = min(best, time.perf_counter() - t)
    return n * STEPS / best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1024, help="envs per batch (default 1024)")
    a = ap.parse_args(argv)
    if a.n < 2:
        ap.error(f"--n must be >= 2, got {a.n}")
    t0 = time.perf_counter()
    circuits = [random_track(seed, n_points=N_POINTS) for seed in range(a.n)]
    t_tracks = time.perf_counter() - t0
    t0 = time.perf_counter()
    different = core.make_params_set(circuits, start="anywhere")
    t_set = time.perf_counter() - t0
    one = core.make_params(circuits[0], start="anywhere")
    copies = core.make_params_set([circuits[0]] * a.n, start="anywhere")
    rates = {}
    for label, params in (("one track", one), (f"{a.n} copies", copies),
                          (f"{a.n} tracks", different)):  # fmt: skip
        run, state = _runner(params, a.n)
        rates[label] = _rate(run, state, a.n)
    print(f"N = {a.n} envs, {STEPS} steps per run, best of 3; load average "
          f"{os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"built {a.n} circuits in {t_tracks:.1f} s, their params and QSS references in "
          f"{t_set:.1f} s")  # fmt: skip
    base = rates[f"{a.n} copies"]
    print(f"{'batch':>16} {'env-steps/s':>12} {'vs copies':>10}")
    for label, rate in rates.items():
        print(f"{label:>16} {rate:12.0f} {rate / base:10.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
