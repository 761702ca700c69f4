"""Compile a small JAX program to one Numba function: a jaxpr lowered to scalar Python code.

One env's step is a few thousand scalar operations. XLA's CPU runtime runs it as a few hundred
kernels, one call each, and their calls cost more than the arithmetic
(``benchmarks/step_profile.py``). :func:`compile_numba` traces the same JAX function, writes
each operation of its jaxpr as one scalar statement (an array of ``n`` values becomes ``n``
variables), and compiles the whole program with Numba into one machine-code function. The
model stays written once, in JAX: this is a second compiler for its program, like XLA, not a
second copy of it.

What it takes: a function of 1-D float32 arrays returning one 1-D array, whose jaxpr uses the
elementwise primitives of :mod:`f1_env.accel.jaxpr_rules` and the structural ones of
``_Compiler``'s ``p_*`` methods (elementwise arithmetic, comparisons, selects, casts, slices
and concatenations, lookups into constant arrays by a traced index, nested ``jit`` /
``custom_jvp_call``, ``checkpoint_name`` labels and a ``scan`` without per-step inputs).
Anything else raises :class:`Unsupported`, naming the primitive. Arrays closed over by the
function are constants of the compiled code.

The float32 arithmetic is IEEE, operation for operation, as in XLA, except where the two
compilers differ: ``tanh`` and the trigonometric functions (XLA's approximations against the
C library's), sums of more than two floats (XLA may reorder them), the fused multiply-adds
XLA may form, and subnormal numbers (XLA's CPU code flushes them to zero; the kernel keeps
them). The results then differ in the last bits; ``tests/test_jaxpr_numba.py`` checks the
rest bit for bit against XLA and the env's step to float32 rounding.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Callable

import jax
import numpy as np
from jax.extend import core as jcore

from f1_env.accel.jaxpr_rules import (
    _ELEMENTWISE,
    _FLOAT_ONLY,
    _FOLD,
    _int_wrap,
    _integer_pow,
    _minmax,
)
from f1_env.accel.jaxpr_writer import BIG, Unsupported, _Val, _Writer
from f1_env.accel.kernels import (  # noqa: F401  (the kernels' cache, re-exported)
    _KERNELS,
    CACHE_ENV_VAR,
    cache_folder,
    compiled,
    kernel_of,
)

_NAME = re.compile(r"^[A-Za-z_]\w*$")


class _Compiler:
    def __init__(self):
        self.w = _Writer()

    # -- values
    def read(self, env, v) -> _Val:
        if isinstance(v, jcore.Literal):
            value = np.asarray(v.val, dtype=v.aval.dtype)
            if value.dtype in (np.float32, np.int32) and value.shape == ():
                return self.w.parameter(value)
            return self.w.const(value)
        return env[v]

    def scalars(self, val: _Val) -> np.ndarray:
        if val.table is not None and val.names.size and val.names.reshape(-1)[0] is None:
            raise Unsupported(
                f"an array of {val.names.size} elements used elementwise (only lookups into "
                f"arrays of over {BIG} elements are written)"
            )
        return val.names

    # -- the program
    def jaxpr(self, jaxpr, consts, args):
        env = {}
        for v, c in zip(jaxpr.constvars, consts):
            env[v] = self.w.runtime(np.asarray(c))
        for v, a in zip(jaxpr.invars, args):
            env[v] = a
        for eqn in jaxpr.eqns:
            ins = [self.read(env, v) for v in eqn.invars]
            outs = self.eqn(eqn, ins)
            for v, o in zip(eqn.outvars, outs):
                if not isinstance(v, jcore.DropVar):
                    env[v] = o
        return [self.read(env, v) for v in jaxpr.outvars]

    def eqn(self, eqn, ins):
        name = eqn.primitive.name
        p = eqn.params
        out_avals = [v.aval for v in eqn.outvars]
        if name in _ELEMENTWISE:
            return [self.elementwise(_ELEMENTWISE[name], name, ins, out_avals[0])]
        if name == "integer_pow":
            return [self.elementwise(_integer_pow(p["y"]), name, ins, out_avals[0])]
        method = getattr(self, "p_" + name, None)
        if method is None:
            raise Unsupported(f"primitive {name!r}")
        return method(ins, p, out_avals)

    def elementwise(self, fn, name, ins, aval):
        idt = ins[0].dtype
        if name in _FLOAT_ONLY and idt != np.float32:
            raise Unsupported(f"{name} of {idt}")
        if idt == np.float64:
            raise Unsupported("float64 arithmetic")
        shape = aval.shape
        arrs = [np.broadcast_to(self.scalars(x), shape) for x in ins]
        out = np.empty(shape, object)
        w = self.w
        fold = _FOLD.get(name)
        for idx in np.ndindex(*shape):
            args = [a[idx] for a in arrs]
            if fold is not None and all(a in w.consts for a in args):
                with np.errstate(all="ignore"):
                    value = fold(*(w.consts[a] for a in args))
                if value is not None:
                    out[idx] = w.constant(value, aval.dtype)
                    continue
            out[idx] = self.bind(fn(*args, aval.dtype, idt))
        return _Val(out, aval.dtype)

    def bind(self, expr: str) -> str:
        """A name for ``expr``: itself when it is one already."""
        return expr if _NAME.match(expr) else self.w.assign(expr)

    # -- structural primitives: rearrange the element names, no code
    def _same(self, ins, names, aval):
        return [_Val(np.asarray(names, object).reshape(aval.shape), aval.dtype)]

    def p_reshape(self, ins, p, avals):
        return self._same(ins, self.scalars(ins[0]).reshape(-1), avals[0])

    p_squeeze = p_reshape

    def p_broadcast_in_dim(self, ins, p, avals):
        x = self.scalars(ins[0])
        shape, dims = p["shape"], p["broadcast_dimensions"]
        expanded = [1] * len(shape)
        for i, d in enumerate(dims):
            expanded[d] = x.shape[i]
        return self._same(ins, np.broadcast_to(x.reshape(expanded), shape), avals[0])

    def p_slice(self, ins, p, avals):
        x = self.scalars(ins[0])
        strides = p["strides"] or (1,) * x.ndim
        sl = tuple(
            slice(a, b, s) for a, b, s in zip(p["start_indices"], p["limit_indices"], strides)
        )
        return self._same(ins, x[sl], avals[0])

    def p_concatenate(self, ins, p, avals):
        return self._same(
            ins, np.concatenate([self.scalars(x) for x in ins], axis=p["dimension"]), avals[0]
        )

    def p_stack(self, ins, p, avals):
        return self._same(ins, np.stack([self.scalars(x) for x in ins], axis=p["axis"]), avals[0])

    def p_split(self, ins, p, avals):
        x = self.scalars(ins[0])
        cuts = np.cumsum(p["sizes"])[:-1]
        parts = np.split(x, cuts, axis=p["axis"])
        return [_Val(part, a.dtype) for part, a in zip(parts, avals)]

    def p_rev(self, ins, p, avals):
        x = self.scalars(ins[0])
        return self._same(ins, np.flip(x, axis=tuple(p["dimensions"])), avals[0])

    def p_transpose(self, ins, p, avals):
        return self._same(ins, np.transpose(self.scalars(ins[0]), p["permutation"]), avals[0])

    def p_iota(self, ins, p, avals):
        a = avals[0]
        shape, dim = p["shape"], p["dimension"]
        vals = np.broadcast_to(
            np.arange(shape[dim]).reshape([-1 if i == dim else 1 for i in range(len(shape))]),
            shape,
        )
        return [self.w.const(vals.astype(a.dtype))]

    def p_copy(self, ins, p, avals):
        return [ins[0]]

    p_copy_p = p_copy
    p_name = p_copy  # jax.ad_checkpoint.checkpoint_name: a label, the identity

    def p_reduce_and(self, ins, p, avals):
        return self._reduce(ins[0], p["axes"], avals[0], lambda xs: " & ".join(xs))

    def p_reduce_or(self, ins, p, avals):
        return self._reduce(ins[0], p["axes"], avals[0], lambda xs: " | ".join(xs))

    def p_reduce_sum(self, ins, p, avals):
        dt = avals[0].dtype
        return self._reduce(
            ins[0], p["axes"], avals[0], lambda xs: _int_wrap("(" + " + ".join(xs) + ")", dt)
        )

    def p_reduce_max(self, ins, p, avals):
        return self._reduce_pairwise(ins[0], p["axes"], avals[0], "max")

    def p_reduce_min(self, ins, p, avals):
        return self._reduce_pairwise(ins[0], p["axes"], avals[0], "min")

    def _reduce(self, x, axes, aval, join):
        names = self.scalars(x)
        if not axes:
            return [_Val(names.reshape(aval.shape), aval.dtype)]
        kept = [d for d in range(names.ndim) if d not in axes]
        moved = np.transpose(names, kept + list(axes)).reshape(aval.shape + (-1,))
        out = np.empty(aval.shape, object)
        for idx in np.ndindex(*aval.shape):
            out[idx] = self.w.assign(join(list(moved[idx])))
        return [_Val(out, aval.dtype)]

    def _reduce_pairwise(self, x, axes, aval, fn):
        f = _minmax(fn)

        def join(xs):
            acc = xs[0]
            for y in xs[1:]:
                acc = f(acc, y, aval.dtype, aval.dtype)
            return acc

        return self._reduce(x, axes, aval, join)

    def p_select_n(self, ins, p, avals):
        pred, *cases = ins
        aval = avals[0]
        shape = aval.shape
        pn = np.broadcast_to(self.scalars(pred), shape)
        cs = [np.broadcast_to(self.scalars(c), shape) for c in cases]
        out = np.empty(shape, object)
        consts = self.w.consts
        for idx in np.ndindex(*shape):
            if pn[idx] in consts:  # a constant choice
                out[idx] = cs[int(consts[pn[idx]])][idx]
                continue
            if all(c[idx] == cs[0][idx] for c in cs):
                out[idx] = cs[0][idx]
                continue
            if len(cs) == 2 and pred.dtype == np.bool_:
                expr = f"_sel({pn[idx]}, {cs[1][idx]}, {cs[0][idx]})"
            else:  # an integer case index
                expr = cs[-1][idx]
                for k in range(len(cs) - 2, -1, -1):
                    expr = f"_sel({pn[idx]} == {k}, {cs[k][idx]}, {expr})"
            out[idx] = self.w.assign(expr)
        return [_Val(out, aval.dtype)]

    def p_clamp(self, ins, p, avals):
        lo, x, hi = ins
        inner = self.elementwise(_ELEMENTWISE["max"], "max", [x, lo], avals[0])
        return [self.elementwise(_ELEMENTWISE["min"], "min", [inner, hi], avals[0])]

    # -- lookups by a traced index
    def _table(self, val: _Val) -> str:
        if val.table is not None:
            return val.table
        if val.names.ndim != 1:
            raise Unsupported("a lookup into a computed array of more than one dimension")
        # a computed 1-D array: a tuple of its scalars, indexed at run time
        return self.w.assign("(" + ", ".join(val.names) + ",)")

    def p_dynamic_slice(self, ins, p, avals):
        x, *starts = ins
        if len(x.shape) != 1 or len(starts) != 1:
            raise Unsupported("dynamic_slice of more than one dimension")
        (k,) = p["slice_sizes"]
        table = self._table(x)
        (s,) = self.scalars(starts[0]).reshape(-1)
        start = self.w.assign(f"min(max(np.int64({s}), 0), len({table}) - {k})")
        out = np.array([self.w.assign(f"{table}[{start} + {j}]") for j in range(k)], object)
        return [_Val(out, avals[0].dtype)]

    def p_gather(self, ins, p, avals):
        x, idx = ins
        dn = p["dimension_numbers"]
        if not (
            len(x.shape) == 1
            and tuple(dn.offset_dims) == ()
            and tuple(dn.collapsed_slice_dims) == (0,)
            and tuple(dn.start_index_map) == (0,)
            and tuple(p["slice_sizes"]) == (1,)
            and idx.shape[-1] == 1
        ):
            raise Unsupported(f"gather with {dn}")
        mode = str(p["mode"])
        if "FILL" in mode:
            raise Unsupported("gather with mode fill")
        table = self._table(x)
        ids = self.scalars(idx)[..., 0]
        out = np.empty(ids.shape, object)
        for i in np.ndindex(*ids.shape):
            out[i] = self.w.assign(f"{table}[min(max(np.int64({ids[i]}), 0), len({table}) - 1)]")
        return [_Val(out, avals[0].dtype)]

    # -- nested programs
    def p_jit(self, ins, p, avals):
        cj = p["jaxpr"]
        return self.jaxpr(cj.jaxpr, cj.consts, ins)

    p_pjit = p_jit
    p_closed_call = p_jit

    def p_custom_jvp_call(self, ins, p, avals):
        cj = p["call_jaxpr"]
        return self.jaxpr(cj.jaxpr, cj.consts, ins)

    def p_custom_vjp_call(self, ins, p, avals):
        cj = p["call_jaxpr"]
        return self.jaxpr(cj.jaxpr, cj.consts, ins)

    def p_scan(self, ins, p, avals):
        nc, nk, length = p["num_consts"], p["num_carry"], p["length"]
        if len(ins) != nc + nk:
            raise Unsupported("scan over per-step inputs (xs)")
        if p["reverse"]:
            raise Unsupported("reversed scan")
        consts, init = ins[:nc], ins[nc:]
        cj = p["jaxpr"]
        w = self.w
        # loop-carried variables, one per element
        carried = []
        for c in init:
            names = np.empty(c.shape, object)
            for idx in np.ndindex(*c.shape):
                names[idx] = w.fresh(self.scalars(c)[idx])
            carried.append(_Val(names, c.dtype))
        ys_avals = avals[nk:]
        ys_bufs = []
        for a in ys_avals:
            if a.dtype == np.bool_:
                raise Unsupported("scan with boolean per-step outputs")
            ys_bufs.append(w.fresh(f"np.empty({tuple(a.shape)}, np.{np.dtype(a.dtype).name})"))
        i = w.name("i")
        w.emit(f"for {i} in range({length}):")
        w.indent += 1
        w.scopes.append({})
        outs = self.jaxpr(cj.jaxpr, cj.consts, list(consts) + carried)
        lhs, rhs = [], []
        for c, o in zip(carried, outs[:nk]):
            lhs += list(c.names.reshape(-1))
            rhs += list(self.scalars(o).reshape(-1))
        if lhs:
            w.emit(", ".join(lhs) + ", = " + ", ".join(rhs) + ",")
        for buf, y in zip(ys_bufs, outs[nk:]):
            ys = self.scalars(y)
            for idx in np.ndindex(*ys.shape):
                w.emit(f"{buf}[{', '.join((i, *map(str, idx)))}] = {ys[idx]}")
        w.scopes.pop()
        w.indent -= 1
        result = list(carried)
        for buf, a in zip(ys_bufs, ys_avals):
            names = np.empty(a.shape, object)
            for idx in np.ndindex(*a.shape):
                names[idx] = w.fresh(f"{buf}[{', '.join(map(str, idx))}]")
            result.append(_Val(names, a.dtype))
        return result


_PRELUDE = '''"""Generated by f1_env.accel.jaxpr_numba from a traced JAX program."""
# compiled against {versions}
import numpy as np
from f1_env.accel.numba_ops import (
    _sel, _fmax, _fmin, _fsign, _isign, _idiv, _irem, _f2i_int32, _bits_f2i, _bits_i2f,
    _NAN32, _INF32,
)
'''


class Program:
    """A traced program's generated source and the constants it takes at run time."""

    def __init__(self, source, n_args, p: np.ndarray, q: np.ndarray, tables: list[np.ndarray]):
        self.source, self.n_args, self.p, self.q, self.tables = source, n_args, p, q, tables

    @property
    def constants(self) -> tuple[np.ndarray, ...]:
        """The kernel's arguments after the program's own: ``P``, ``Q`` and the tables."""
        return (self.p, self.q, *self.tables)

    @property
    def key(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()[:24]


def lower(fn: Callable, *args) -> Program:
    """``fn`` traced at ``args`` (1-D float32 arrays) and written as Python source."""
    closed = jax.make_jaxpr(fn)(*args)
    comp = _Compiler()
    w = comp.w
    ins = []
    for k, a in enumerate(args):
        a = np.asarray(a)
        if a.ndim != 1 or a.dtype != np.float32:
            raise Unsupported(
                f"argument {k}: a 1-D float32 array is needed, got {a.dtype}{a.shape}"
            )
        names = np.array([w.assign(f"x{k}[{j}]") for j in range(a.shape[0])], object)
        ins.append(_Val(names, np.float32))
    outs = comp.jaxpr(closed.jaxpr, closed.consts, ins)
    if len(outs) != 1 or len(outs[0].shape) != 1:
        raise Unsupported("the program must return one 1-D array")
    out = outs[0]
    names = comp.scalars(out)
    dt = np.dtype(out.dtype).name
    w.emit(f"out = np.empty({names.shape[0]}, np.{dt})")
    for j, n in enumerate(names):
        w.emit(f"out[{j}] = {n}")
    w.emit("return out")
    params = [f"x{k}" for k in range(len(args))] + ["P", "Q"]
    params += [f"T{j}" for j in range(len(w.tables))]
    src = (
        _PRELUDE.format(versions=_versions())
        + w.constants_source()
        + f"\n\ndef kernel({', '.join(params)}):\n"
        + "\n".join(w.lines)
        + "\n"
    )
    p = np.concatenate(w.p_values) if w.p_values else np.zeros(1, np.float32)
    q = np.concatenate(w.q_values) if w.q_values else np.zeros(1, np.int32)
    return Program(src, len(args), p.astype(np.float32), q.astype(np.int32), w.tables)


def _versions() -> str:
    """What a cached kernel's machine code depends on besides its own source: Numba's
    version and the source of the scalar operations it calls (so that a new version of
    either compiles the kernel anew)."""
    import numba

    from f1_env.accel import numba_ops

    ops = hashlib.sha256(Path(numba_ops.__file__).read_bytes()).hexdigest()[:16]
    return f"numba {numba.__version__}, numba_ops {ops}"


def compile_numba(fn: Callable, *args) -> Callable:
    """``fn`` (1-D float32 arrays -> one 1-D array) as one compiled function of the same
    arrays, traced at ``args``' shapes. Raises :class:`Unsupported` for what it cannot
    write."""
    return compiled(lower(fn, *args))
