"""The elementwise primitives of :mod:`f1_env.accel.jaxpr_numba`: each as a function of its
operands' expressions, the output dtype and the input dtype, returning one scalar expression;
and the NumPy scalar arithmetic that folds an operation of constants while writing."""

from __future__ import annotations

from typing import Callable

import numpy as np

from f1_env.accel.jaxpr_writer import Unsupported, _fmt_const


# ---- elementwise primitives: (args, out dtype, in dtype) -> expression
def _int_wrap(expr, dtype):
    return f"np.{np.dtype(dtype).name}({expr})" if np.dtype(dtype).kind in "iu" else expr


def _binop(op):
    def f(a, b, dt, idt):
        return _int_wrap(f"({a} {op} {b})", dt)

    return f


def _div(a, b, dt, idt):
    if np.dtype(dt).kind in "iu":
        return f"_idiv({a}, {b})"
    return f"({a} / {b})"


def _bool_or_int(op_bool, op_int):
    def f(a, b, dt, idt):
        if np.dtype(dt) == np.bool_:
            return f"({a} {op_bool} {b})"
        return _int_wrap(f"({a} {op_int} {b})", dt)

    return f


def _not(a, dt, idt):
    return f"(not {a})" if np.dtype(dt) == np.bool_ else _int_wrap(f"(~{a})", dt)


def _minmax(fn):
    def f(a, b, dt, idt):
        if np.dtype(dt).kind == "f":
            return f"_f{fn}({a}, {b})"
        return f"{fn}({a}, {b})"

    return f


def _convert(a, dt, idt):
    dt, idt = np.dtype(dt), np.dtype(idt)
    if dt == idt:
        return a
    if dt == np.bool_:
        return f"({a} != 0)"
    if dt.kind == "f":
        return f"np.{dt.name}({a})"
    if dt.kind in "iu" and idt.kind == "f":
        return f"_f2i_{dt.name}({a})"
    if dt.kind in "iu":
        return f"np.{dt.name}({a})"
    raise Unsupported(f"convert_element_type {idt} -> {dt}")


def _bitcast(a, dt, idt):
    dt, idt = np.dtype(dt), np.dtype(idt)
    if (idt, dt) == (np.dtype(np.float32), np.dtype(np.int32)):
        return f"_bits_f2i({a})"
    if (idt, dt) == (np.dtype(np.int32), np.dtype(np.float32)):
        return f"_bits_i2f({a})"
    raise Unsupported(f"bitcast_convert_type {idt} -> {dt}")


def _integer_pow(y):
    def f(a, dt, idt):
        if y == 0:
            return _fmt_const(1, dt)
        n = abs(y)
        # binary exponentiation, as XLA expands integer_pow
        acc, base, e = None, a, n
        while e:
            if e & 1:
                acc = base if acc is None else f"({acc} * {base})"
            e >>= 1
            if e:
                base = f"({base} * {base})"
        if y < 0:
            return f"({_fmt_const(1, dt)} / {acc})"
        return _int_wrap(acc, dt)

    return f


_ELEMENTWISE: dict[str, Callable] = {
    "add": _binop("+"),
    "add_any": _binop("+"),
    "sub": _binop("-"),
    "mul": _binop("*"),
    "div": _div,
    "rem": lambda a, b, dt, idt: (
        f"np.fmod({a}, {b})" if np.dtype(dt).kind == "f" else f"_irem({a}, {b})"
    ),
    "max": _minmax("max"),
    "min": _minmax("min"),
    "lt": lambda a, b, dt, idt: f"({a} < {b})",
    "le": lambda a, b, dt, idt: f"({a} <= {b})",
    "gt": lambda a, b, dt, idt: f"({a} > {b})",
    "ge": lambda a, b, dt, idt: f"({a} >= {b})",
    "eq": lambda a, b, dt, idt: f"({a} == {b})",
    "ne": lambda a, b, dt, idt: f"({a} != {b})",
    "and": _bool_or_int("&", "&"),
    "or": _bool_or_int("|", "|"),
    "not": _not,
    "neg": lambda a, dt, idt: _int_wrap(f"(-{a})", dt),
    "abs": lambda a, dt, idt: _int_wrap(f"abs({a})", dt),
    "sign": lambda a, dt, idt: f"_fsign({a})" if np.dtype(dt).kind == "f" else f"_isign({a})",
    "floor": lambda a, dt, idt: f"np.float32(np.floor({a}))",
    "ceil": lambda a, dt, idt: f"np.float32(np.ceil({a}))",
    "sqrt": lambda a, dt, idt: f"np.sqrt({a})",
    "tanh": lambda a, dt, idt: f"np.tanh({a})",
    "exp": lambda a, dt, idt: f"np.exp({a})",
    "log": lambda a, dt, idt: f"np.log({a})",
    "sin": lambda a, dt, idt: f"np.sin({a})",
    "cos": lambda a, dt, idt: f"np.cos({a})",
    "tan": lambda a, dt, idt: f"np.tan({a})",
    "asin": lambda a, dt, idt: f"np.arcsin({a})",
    "atan": lambda a, dt, idt: f"np.arctan({a})",
    "atan2": lambda a, b, dt, idt: f"np.arctan2({a}, {b})",
    "square": lambda a, dt, idt: _int_wrap(f"({a} * {a})", dt),
    "is_finite": lambda a, dt, idt: f"np.isfinite({a})",
    "convert_element_type": _convert,
    "bitcast_convert_type": _bitcast,
}


def _fold_max(a, b):
    if a.dtype.kind != "f":
        return max(a, b)
    if a != a or a > b:
        return a
    if b != b or b > a:
        return b
    return b if np.signbit(a) else a


def _fold_min(a, b):
    if a.dtype.kind != "f":
        return min(a, b)
    if a != a or a < b:
        return a
    if b != b or b < a:
        return b
    return a if np.signbit(a) else b


# Operations evaluated while writing when all their operands are constants: NumPy's scalar
# arithmetic on the same dtypes is the same IEEE arithmetic. The cast to the output dtype
# follows in Writer.constant. None: not folded.
_FOLD: dict[str, Callable] = {
    "add": lambda a, b: a + b,
    "add_any": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b if a.dtype.kind == "f" else None,
    "max": _fold_max,
    "min": _fold_min,
    "neg": lambda a: -a,
    "abs": lambda a: abs(a),
    "lt": lambda a, b: a < b,
    "le": lambda a, b: a <= b,
    "gt": lambda a, b: a > b,
    "ge": lambda a, b: a >= b,
    "eq": lambda a, b: a == b,
    "ne": lambda a, b: a != b,
    "and": lambda a, b: a & b,
    "or": lambda a, b: a | b,
    "not": lambda a: (not a) if a.dtype == np.bool_ else ~a,
    "square": lambda a: a * a,
    "sqrt": lambda a: np.sqrt(a),
    "floor": lambda a: np.floor(a),
    "is_finite": lambda a: np.isfinite(a),
    "convert_element_type": lambda a: None if a.dtype.kind == "f" else a,
}
_FLOAT_ONLY = {
    "floor", "ceil", "sqrt", "tanh", "exp", "log", "sin", "cos", "tan", "asin", "atan", "atan2",
    "is_finite",
}  # fmt: skip
