"""f1_env.accel.fusion: values a batched program computes once."""

import re

import jax
import jax.numpy as jnp
import numpy as np
from jax.ad_checkpoint import checkpoint_name

from f1_env.accel import fusion
from f1_env.envs import core
from f1_env.physics import dynamics
from f1_env.track import builtin as tracks

# Optimized-HLO instructions that move or relabel values rather than compute them.
_NOT_ARITHMETIC = {
    "parameter",
    "constant",
    "broadcast",
    "bitcast",
    "reshape",
    "slice",
    "tuple",
    "get-tuple-element",
    "copy",
    "transpose",
    "iota",
    "concatenate",
    "dynamic-slice",
    "dynamic-update-slice",
    "convert",
    "bitcast-convert",
    "fusion",
}


def _executed_ops(hlo: str, trips: int) -> int:
    """Arithmetic instructions a call of the compiled program runs per batch element: those
    of the entry computation and its fusions, plus ``trips`` times those of its while loop's
    body and the body's fusions."""
    comps = {
        m.group(1): m.group(2)
        for m in re.finditer(r"\n(?:ENTRY )?%([\w.\-]+) [^\n]*\{\n(.*?)\n\}", hlo, re.S)
    }

    def ops(body):
        own = re.findall(r"= [^=]*? ([a-z][\w\-]*)\(", body)
        fused = re.findall(r" fusion\([^\n]*?calls=%([\w.\-]+)", body)
        return sum(op not in _NOT_ARITHMETIC for op in own) + sum(ops(comps[c]) for c in fused)

    entry = hlo[hlo.index("\nENTRY") :]
    entry = entry[: entry.index("\n}")]
    (body,) = re.findall(r" while\(.*?body=%([\w.\-]+)", hlo)
    return ops(entry) + trips * ops(comps[body])


def test_only_the_named_values_are_divided():
    def fn(x):
        a = checkpoint_name(x * 2.0, "kept")
        b = checkpoint_name(x * 3.0, "other")
        return a + b

    x = jnp.arange(3.0)
    assert "div" not in str(jax.make_jaxpr(fn)(x))  # the name alone is the identity
    jaxpr = str(jax.make_jaxpr(fusion.computed_once(fn, ("kept",)))(x, fusion.ONE))
    assert jaxpr.count(" div ") == 1 and "name[name=other]" in jaxpr


def test_the_named_values_inside_a_scan_are_found():
    def fn(x):
        def body(c, _):
            return checkpoint_name(c * 1.5, "stage") + 1.0, None

        return jax.lax.scan(body, x, None, length=3)[0]

    x = jnp.arange(4.0)
    once = fusion.computed_once(jax.vmap(fn), ("stage",))
    assert " div " in str(jax.make_jaxpr(once)(x[None], fusion.ONE))
    np.testing.assert_array_equal(
        jax.jit(once)(x[None], fusion.ONE), jax.jit(jax.vmap(fn))(x[None])
    )


def test_the_rewrite_leaves_every_float_as_it_is():
    normal = np.array(
        [0.0, -0.0, 3.4e38, -1.2e-38, np.inf, -np.inf, 1.0 + 2**-23, np.pi], np.float32
    )
    subnormal = np.array([1e-45, -1e-40], np.float32)

    def named(v, k):
        return checkpoint_name((v, k), "s"), v * 1.0

    @jax.jit
    def f(v, k, one):
        (v, k), _ = fusion.computed_once(named, ("s",))(v, k, one)
        return (v, k), v * one  # XLA's CPU arithmetic flushes subnormals

    (v, k), times_one = f(np.concatenate([normal, subnormal]), jnp.int32(3), np.float32(1.0))
    bits = np.asarray(v).view(np.int32)
    np.testing.assert_array_equal(bits[: len(normal)], normal.view(np.int32))
    np.testing.assert_array_equal(bits, np.asarray(times_one).view(np.int32))
    assert k.dtype == jnp.int32 and int(k) == 3
    assert np.isnan(np.asarray(f(np.float32(np.nan), 0, np.float32(1.0))[0][0]))


def test_computed_once_cuts_the_batched_step_and_keeps_its_values():
    params = core.make_params(tracks.get("seed_sector"), randomize_start=True)
    n = 64
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    _, state = jax.vmap(core.reset, in_axes=(0, None))(keys, params)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (n, 3), minval=-1.0, maxval=1.0)
    step = jax.vmap(core.step, in_axes=(None, 0, 0, None))

    def plain(state, actions, one):
        return step(None, state, actions, params)

    def once(state, actions, one):
        named = (dynamics.ROS2_STAGE,)
        stepped = fusion.computed_once(lambda s, a: step(None, s, a, params), named)
        return stepped(state, actions, one)

    one = np.float32(1.0)
    compiled = {f.__name__: jax.jit(f).lower(state, actions, one).compile() for f in (plain, once)}
    trips = params.num_substeps
    ops = {k: _executed_ops(c.as_text(), trips) for k, c in compiled.items()}
    # XLA duplicates the ROS2 stages into each of the state's kernels; computed once, the
    # arithmetic of a step falls by about half (the jaxpr has ~12 000 operations a step).
    assert ops["once"] < 0.6 * ops["plain"], ops
    a, b = (jax.tree_util.tree_leaves(c(state, actions, one)) for c in compiled.values())
    for x, y in zip(a, b):
        if jnp.issubdtype(x.dtype, jnp.floating):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=2e-5, atol=1e-5)
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
