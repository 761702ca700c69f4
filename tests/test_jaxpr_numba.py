"""f1_env.accel.jaxpr_numba: JAX programs compiled to one Numba function, checked against XLA's
own results for the same program (jax.jit) on ordinary and special values."""

from __future__ import annotations

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.accel import jaxpr_numba, kernels

# Values whose products and quotients are never subnormal: XLA's CPU code flushes subnormal
# results to zero, the kernel keeps them (see the module's docstring).
SPECIAL = np.array(
    [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.7, 1e-15, -1e20, 2.5e9, -3e9, np.inf, -np.inf, np.nan],
    np.float32,
)


def both(fn, *args):
    """(XLA's result, the compiled kernel's) for ``fn`` at ``args``."""
    args = [np.asarray(a, np.float32) for a in args]
    want = np.asarray(jax.jit(fn)(*args))
    got = jaxpr_numba.compile_numba(fn, *args)(*args)
    return want, got


def assert_same_bits(want, got):
    """Equal bit for bit, signed zeros included; a NaN is a NaN (its sign and payload carry
    no meaning)."""
    assert want.dtype == got.dtype and want.shape == got.shape
    nan = np.isnan(want)
    np.testing.assert_array_equal(nan, np.isnan(got))
    np.testing.assert_array_equal(want[~nan].view(np.uint32), got[~nan].view(np.uint32))


def pairs():
    a, b = np.meshgrid(SPECIAL, SPECIAL)
    return a.ravel(), b.ravel()


def few_pairs():
    """Pairs of the signed zeros, ones, infinities and NaN, and two ordinary values."""
    v = SPECIAL[[0, 1, 2, 5, 11, 12, 13]]
    a, b = np.meshgrid(v, v)
    return a.ravel(), b.ravel()


@pytest.mark.parametrize(
    "op",
    [jnp.add, jnp.subtract, jnp.multiply, jnp.divide, lax.max, lax.min, lax.rem],
    ids=["add", "sub", "mul", "div", "max", "min", "rem"],
)
def test_binary_float_ops_are_xlas_bit_for_bit(op):
    a, b = pairs()
    assert_same_bits(*both(lambda x, y: op(x, y), a, b))


@pytest.mark.parametrize(
    "op",
    [jnp.negative, jnp.abs, jnp.sign, jnp.floor, jnp.sqrt, jnp.square, lambda x: x**-2],
    ids=["neg", "abs", "sign", "floor", "sqrt", "square", "pow-2"],
)
def test_unary_float_ops_are_xlas_bit_for_bit(op):
    assert_same_bits(*both(op, SPECIAL))


def test_tanh_within_four_ulp_of_xla():
    x = np.linspace(-12, 12, 61, dtype=np.float32)
    want, got = both(jnp.tanh, x)
    ulp = np.abs(want.view(np.int32).astype(np.int64) - got.view(np.int32).astype(np.int64))
    assert ulp.max() <= 4


def test_comparisons_selects_and_finiteness():
    a, b = few_pairs()

    def fn(x, y):
        return jnp.concatenate(
            [
                jnp.where(x < y, x, y),
                jnp.where(x >= y, 1.0, 0.0).astype(jnp.float32),
                (x == y).astype(jnp.float32),
                (x != y).astype(jnp.float32),
                jnp.isfinite(x).astype(jnp.float32),
                jnp.where((x > 0) & ~(y > 0) | (x < -1), x, -y),
            ]
        )

    assert_same_bits(*both(fn, a, b))


def test_casts_saturate_and_bitcasts_keep_bits():
    """float -> int32 rounds toward zero, saturates and sends NaN to 0, as XLA does."""

    def fn(x):
        i = x.astype(jnp.int32)
        bits = lax.bitcast_convert_type(x, jnp.int32)
        back = lax.bitcast_convert_type(bits + 1, jnp.float32)
        return jnp.concatenate(
            [i.astype(jnp.float32), (i // 3).astype(jnp.float32), (i % 3).astype(jnp.float32), back]
        )

    assert_same_bits(*both(fn, SPECIAL))


def test_integer_division_by_zero_and_negative_operands():
    def fn(x, y):
        i, j = x.astype(jnp.int32), y.astype(jnp.int32)
        return jnp.concatenate(
            [lax.div(i, j).astype(jnp.float32), lax.rem(i, j).astype(jnp.float32)]
        )

    a, b = np.meshgrid(np.arange(-7, 8, dtype=np.float32), np.arange(-3, 4, dtype=np.float32))
    assert_same_bits(*both(fn, a.ravel(), b.ravel()))


def test_lookups_clamp_their_index_as_xla():
    table = jnp.linspace(-1.0, 2.0, 300, dtype=jnp.float32)  # a table (over BIG elements)
    small = jnp.array([5.0, 6.0, 7.0, 8.0], jnp.float32)

    def fn(x):
        i = jnp.floor(x).astype(jnp.int32)
        near = [lax.dynamic_slice(table, (i[k],), (2,)) for k in range(x.shape[0])]
        return jnp.concatenate(
            [
                *near,
                table[jnp.clip(i, -5, 400)],
                small[jnp.clip(i, 0, 3)],
                lax.dynamic_slice(small * x[0], (i[1],), (2,)),
            ]
        )

    assert_same_bits(*both(fn, np.array([-3.0, 0.0, 17.5, 298.0, 299.0, 1e6], np.float32)))


def test_scan_with_carry_and_outputs_nested_jit_and_custom_jvp():
    @jax.custom_jvp
    def soft(x):
        return x / (1.0 + jnp.abs(x))

    soft.defjvp(lambda p, t: (soft(p[0]), t[0]))

    @jax.jit
    def inner(c, x):  # no product feeds a sum: XLA may fuse those into one rounding (FMA)
        return jnp.maximum(c / 1.1, soft(x)) - c[::-1]

    def fn(x):
        def body(c, _):
            c = inner(c, x[:2])
            return c, c.sum()

        c, ys = lax.scan(body, x[2:4], None, length=5)
        return jnp.concatenate([c, ys])

    assert_same_bits(*both(fn, np.array([0.3, -1.7, 2.0, 0.25], np.float32)))


def test_unsupported_primitives_are_named():
    with pytest.raises(jaxpr_numba.Unsupported, match="sort"):
        jaxpr_numba.lower(lambda x: jnp.sort(x), np.ones(4, np.float32))
    with pytest.raises(jaxpr_numba.Unsupported, match="1-D float32"):
        jaxpr_numba.lower(lambda x: x, np.ones((2, 2), np.float32))


def test_kernels_are_kept_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv(jaxpr_numba.CACHE_ENV_VAR, str(tmp_path))
    x = np.array([1.0, 2.0], np.float32)
    program = jaxpr_numba.lower(lambda v: v * 3.0 + 0.125, x)
    jaxpr_numba._KERNELS.pop(program.key, None)
    kernel = jaxpr_numba.kernel_of(program)
    np.testing.assert_array_equal(
        kernel(x, *program.constants), x * np.float32(3.0) + np.float32(0.125)
    )
    assert (tmp_path / f"f1lap_kernel_{program.key}.py").read_text() == program.source
    assert list((tmp_path / "__pycache__").glob(f"f1lap_kernel_{program.key}*.nbi"))


# --------------------------------------------------------------------------------------------
# The env's step


@pytest.fixture(scope="module")
def envs():
    pair = [gymnasium.make("F1Lap-v0", step_backend=b).unwrapped for b in ("numba", "xla")]
    yield pair
    for e in pair:
        e.close()


def test_the_single_env_steps_with_numba_by_default(envs):
    assert gymnasium.make("F1Lap-v0").unwrapped.step_backend == "numba"
    assert [e.step_backend for e in envs] == ["numba", "xla"]


def test_numba_step_matches_xla_step_from_the_same_states(envs):
    """Each step from the XLA env's state and action: every output of the step (observation,
    next state, reward, info) agrees to float32 rounding."""
    fast, ref = envs
    rng = np.random.default_rng(3)
    ref.reset(seed=5)
    steps = 0
    while steps < 400:
        state = np.array(ref._state)
        a = np.array(
            [rng.uniform(-0.2, 0.2), rng.uniform(0.3, 1.0), rng.uniform(0, 0.1)], np.float32
        )
        want = np.asarray(ref._step_fn(state, a))
        got = fast._step_fn(state, a)
        np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-5)
        _, _, term, trunc, _ = ref.step(a)
        steps += 1
        if term or trunc:
            ref.reset(seed=steps)
    assert steps == 400


def test_step_backend_is_checked():
    with pytest.raises(ValueError, match="step_backend"):
        gymnasium.make("F1Lap-v0", step_backend="cuda")
    from f1_env.track.procedural import random_track

    # The pool of tests/test_track_pool.py: its references are one program, compiled once for
    # the suite (JAX's persistent cache), which the refusal comes after.
    pool = [random_track(seed, n_points=4001) for seed in (0, 1)]
    with pytest.raises(ValueError, match="pool of tracks"):
        gymnasium.make("F1Lap-v0", track=pool, step_backend="numba")


def test_auto_falls_back_to_xla_when_numba_cannot_compile(monkeypatch):
    from numba.core.errors import TypingError

    def refuse(program):
        raise TypingError("refused for the test")

    monkeypatch.setattr(kernels, "kernel_of", refuse)
    with pytest.warns(UserWarning, match="stepping with XLA"):
        env = gymnasium.make("F1Lap-v0").unwrapped
    assert env.step_backend == "xla"
    with pytest.raises(TypingError):
        gymnasium.make("F1Lap-v0", step_backend="numba")
