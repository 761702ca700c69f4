"""Where one single-env step's time goes: the XLA program of ``F1Lap-v0``'s jitted step.

    python benchmarks/step_profile.py     # about a minute (compiles included)

Prints, each the best of 5 x 1 000 calls (``np.asarray`` of the output, as ``env.step`` does):

* the per-call floor: a trivial jitted call with the same input and output buffers;
* the jitted packed step on ``seed_sector`` with the lookup arrays as they are (3 101 points,
  12 kB each), as the batched paths run it;
* the same step with the lookup arrays in 512-byte chunks (``ChunkedArray``), and its ratio
  to the plain one;
* that step rewritten by :func:`f1_env.accel.few_kernels`, as ``env.step`` runs
  it, and the ratio of the two chunked steps' times over the floor;
* ``env.step`` itself (the rewritten step plus the Python around it);
* the census of both compiled programs: kernels (fusions and other thunks) in the entry
  computation and in the body of the substep loop, which runs ``num_substeps`` times;
* what one kernel costs: jitted chains of 1 and 65 reductions of a 4-value vector (each a
  kernel of its own, the arithmetic nil), the difference over 64; and each step's time over
  the floor over its kernels (a call's kernels, the substep loop's counted once a substep);
* the cost of an element of ``sin``, ``cos`` and ``atan`` on a batch of 8 192 float32 values,
  ``jax.numpy``'s (the C library's, one element at a time) against
  :mod:`f1_env.physics.mathfn`'s (vectorised), with a multiply-add for reference.

What it shows, on this machine: XLA's CPU runtime runs a program as a sequence of thunks
(one per fusion, dot, copy, loop), about 90 in the entry and about 80 per substep for the
step as traced, ~400 a call. A thunk executor runs them on its thread pool, in parallel where
the data flow allows, unless every buffer the thunks touch is at most 512 bytes (or there are
at most 8 thunks), when it runs them in sequence on the calling thread. The track's lookup
arrays (3 101 points x 4 bytes per array) make the plain step parallel, and the hand-offs
between threads cost more than the arithmetic; with the arrays in chunks of 128 values the
step runs sequentially. Neither XLA flag nor JAX option sets these thresholds (they are
constants of the runtime), and unrolling the substep loop gives more thunks, not fewer. Most
of the ~400 kernels are XLA's fusion rules at work on a scalar program (a divide read by
several values ends a kernel; each of the loop's state values is a kernel of its own that
recomputes the loop body's arithmetic); ``few_kernels`` rewrites those and leaves 44 +
4 x 17 (``env.step`` runs the rewritten step).

A kernel costs 0.2-1 us here however little it computes (a chain of reductions: 0.7-0.8 us
each; the chunked step over the floor: 0.2-0.3 us a kernel), so the rewritten step's ~110
kernels are much of its time over the floor. Fewer kernels are not always faster, and the
ways to fewer that were measured lose:

* the output's ``concatenate`` written as one elementwise kernel (each piece padded to the
  output's length, picked by constant masks) takes the entry from 44 kernels to 25, and the
  call 1.17x slower (median of 60 interleaved rounds): the fused output evaluates its parts
  for each of its 76 elements;
* the substeps unrolled after the rewrite grew the compiler past 18 GB of memory: every
  substep's values are read by many of the next, and XLA's fusion duplicates them into each;
* XLA's older whole-program CPU runtime (``--xla_cpu_use_thunk_runtime=false``) is no longer
  supported by this jaxlib, and the flag is ignored.

A benchmark, not a test: it asserts nothing; the load average is printed with the numbers.
"""

from __future__ import annotations

import os
import re
import time

import gymnasium as gym
import jax
import numpy as np

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.accel import few_kernels
from f1_env.envs import core, packed
from f1_env.physics import mathfn
from f1_env.track import builtin as tracks
from f1_env.util import jax_runtime

CALLS, REPEATS = 1000, 5


def best_us(fn) -> float:
    """Best mean time of one call [us] over REPEATS runs of CALLS calls."""
    fn()
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(CALLS):
            fn()
        times.append((time.perf_counter() - t0) / CALLS * 1e6)
    return min(times)


def packed_step(params, chunked: bool, rewritten: bool = False):
    """(jitted packed step, state vector, action) of a fresh episode with ``params``, its
    lookup arrays plain or in chunks, the program as traced or rewritten by ``few_kernels``."""
    flat = packed.Flat(params)
    _, state = core.reset(jax.random.PRNGKey(0), params)
    fn = packed.packed_step(packed.one_env_params(params) if chunked else params, flat)
    fn = few_kernels(fn) if rewritten else fn
    return jax.jit(fn), flat.pack(state), np.asarray([0.0, 0.5, -1.0], np.float32)


def census(fn, *args) -> dict[str, int]:
    """Thunk-forming instructions per computation of the compiled program: the entry and
    the body of its (substep) while loop."""
    text = fn.lower(*args).compile().as_text()
    body = re.search(r"while\(.*?body=(%[\w.\-]+)", text)
    out = {}
    for name, pattern in (
        ("entry", r"ENTRY %[\w.\-]+ "),
        ("loop body", (body and re.escape(body.group(1)) + " ")),
    ):
        if not pattern:
            continue
        start = re.search(pattern, text)
        block = text[start.start() : text.index("\n}", start.start())] if start else ""
        ops = re.findall(r"= \S+ (fusion|dot|copy|while|concatenate|dynamic-slice|gather)\(", block)
        out[name] = len(ops)
    return out


def kernel_us(long: int = 65) -> tuple[float, int]:
    """(time of one kernel [us], kernels in the long chain): the best times of a chain of
    ``long`` reductions and of one, each reduction a kernel, the difference per kernel."""
    x = np.ones(4, np.float32)

    def chain(n):
        def run(x):
            for i in range(n):
                x = x + jax.numpy.sum(x * (i + 1.0)) * 1e-3  # a reduction ends a kernel
            return x

        return jax.jit(run)

    short, many = chain(1), chain(long)
    fusions = census(many, x)["entry"]
    t_short = best_us(lambda: np.asarray(short(x)))
    t_long = best_us(lambda: np.asarray(many(x)))
    return (t_long - t_short) / (long - 1), fusions


def math_ns(fn, n: int = 8192, chain: int = 16) -> float:
    """Best time per element [ns] of ``fn`` over ``n`` float32 values, ``chain`` applications
    in one jitted call."""
    x = jax.numpy.asarray(np.random.default_rng(0).uniform(-2.0, 2.0, n).astype(np.float32))

    def run(x):
        for _ in range(chain):
            x = fn(x) * 0.5 + 0.3
        return x

    run = jax.jit(run)
    run(x).block_until_ready()
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(20):
            run(x).block_until_ready()
        times.append((time.perf_counter() - t0) / 20)
    return min(times) * 1e9 / (n * chain)


def main() -> None:
    jax_runtime.run_inline()  # inline CPU dispatch, as F1LapEnv() sets it
    load = "/".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"{os.cpu_count()} CPUs, load avg {load} | jax {jax.__version__}")
    track = tracks.get("seed_sector")
    params = core.make_params(track)
    step, state, action = packed_step(params, chunked=False)
    floor_fn = jax.jit(lambda s, a: s.sum() + a)
    floor = best_us(lambda: np.asarray(floor_fn(state, action)))
    plain = best_us(lambda: np.asarray(step(state, action)))
    c_step, c_state, c_action = packed_step(params, chunked=True)
    chunked = best_us(lambda: np.asarray(c_step(c_state, c_action)))
    f_step, f_state, f_action = packed_step(params, chunked=True, rewritten=True)
    fewer = best_us(lambda: np.asarray(f_step(f_state, f_action)))

    env = gym.make("F1Lap-v0")
    env.reset(seed=0)

    def env_step():
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    full = best_us(env_step)
    kernels = census(c_step, c_state, c_action)
    f_kernels = census(f_step, f_state, f_action)
    rows = [
        ("trivial jitted call (the floor)", floor),
        (f"jitted step, seed_sector, plain lookup arrays ({track.s_m.size} points)", plain),
        ("jitted step, lookup arrays in 512-byte chunks", chunked),
        ("the same rewritten by few_kernels (env.step's)", fewer),
        ("env.step (the rewritten jitted step + Python)", full),
    ]
    for name, us in rows:
        print(f"  {name:<64} {us:8.1f} us")
    print(f"  {'plain / chunked':<64} {plain / chunked:8.2f}")
    print(
        f"  {'chunked / rewritten, over the floor':<64} {(chunked - floor) / (fewer - floor):8.2f}"
    )
    print(f"  {'env.step: Python around the jitted step':<64} {full - fewer:8.1f} us")
    n_sub = int(params.num_substeps)
    for name, k in (("chunked", kernels), ("rewritten", f_kernels)):
        print(
            f"  kernels, {name}: entry {k.get('entry', 0)}, substep loop body "
            f"{k.get('loop body', 0)} x {n_sub} substeps"
        )
    per_kernel, n_kernels = kernel_us()
    print(
        f"  {'one kernel (a chain of reductions, ' + str(n_kernels) + ' kernels)':<64} "
        f"{per_kernel:8.2f} us"
    )
    for name, k, us in (("chunked", kernels, chunked), ("rewritten", f_kernels, fewer)):
        n = k.get("entry", 0) + n_sub * k.get("loop body", 0)
        label = f"the {name} step over the floor, per kernel"
        print(f"  {label:<64} {(us - floor) / n:8.2f} us")
    jnp = jax.numpy
    print("  per element of 8 192 float32 values, jax.numpy / f1_env.physics.mathfn:")
    print(f"    {'multiply-add':<10} {math_ns(lambda x: x * 1.1 + 0.1):6.2f} ns")
    for name, ref, fast in (
        ("sin", jnp.sin, mathfn.sin),
        ("cos", jnp.cos, mathfn.cos),
        ("atan", jnp.arctan, mathfn.atan),
    ):
        print(f"    {name:<10} {math_ns(ref):6.2f} ns / {math_ns(fast):6.2f} ns")


if __name__ == "__main__":
    main()
