"""The generated code of :mod:`f1_env.accel.jaxpr_numba` as it is written: the values of a
jaxpr as names of scalar expressions, and the writer that emits the statements, the literals
and the constants passed at run time."""

from __future__ import annotations

import itertools

import numpy as np

BIG = 64  # an array with more elements than this stays an array (a lookup table), not scalars


class Unsupported(NotImplementedError):
    """The program uses a primitive (or a form of one) that
    :func:`f1_env.accel.jaxpr_numba.compile_numba` cannot write."""


class _Val:
    """A jaxpr value in the generated code: ``names``, an object array of the shape holding
    one scalar expression per element, and ``table``, the name of a global array holding the
    same values (constants only; set for lookups by a traced index)."""

    def __init__(self, names: np.ndarray, dtype, table: str | None = None):
        self.names = names
        self.dtype = np.dtype(dtype)
        self.table = table

    @property
    def shape(self):
        return self.names.shape


def _fmt_const(x, dtype) -> str:
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return "True" if bool(x) else "False"
    if dtype.kind in "iu":
        return f"np.{dtype.name}({int(x)})"
    if dtype == np.float32:
        v = float(np.float32(x))
        if np.isnan(v):
            return "_NAN32"
        if np.isinf(v):
            return "_INF32" if v > 0 else "(-_INF32)"
        return f"np.float32({v!r})"
    raise Unsupported(f"constant of dtype {dtype}")


class _Writer:
    def __init__(self):
        self.lines: list[str] = []
        self.tables: list[np.ndarray] = []
        self.p_values: list[np.ndarray] = []
        self.p_size = 0
        self._slots: dict[tuple, str] = {}  # a literal's dtype and bits -> where it is read
        self.q_values: list[np.ndarray] = []
        self._ids = itertools.count()
        self.indent = 1
        self.scopes: list[dict[str, str]] = [{}]  # expression -> variable, per loop body
        self.consts: dict[str, np.generic] = {}  # constant name -> its value
        self._by_value: dict[tuple, str] = {}

    def constant(self, x, dtype) -> str:
        """The name of a module-level constant holding ``x`` as ``dtype``."""
        dtype = np.dtype(dtype)
        if dtype == np.float64:
            raise Unsupported("float64 constants (the compiler writes float32 programs)")
        v = np.asarray(x).astype(dtype)[()]
        key = (dtype.str, v.tobytes())
        if key not in self._by_value:
            name = f"K{len(self._by_value)}"
            self._by_value[key] = name
            self.consts[name] = v
        return self._by_value[key]

    def constants_source(self) -> str:
        return "".join(f"{n} = {_fmt_const(v, v.dtype)}\n" for n, v in self.consts.items())

    def name(self, prefix="v"):
        return f"{prefix}{next(self._ids)}"

    def emit(self, line: str):
        self.lines.append("    " * self.indent + line)

    def assign(self, expr: str) -> str:
        """A new variable holding ``expr``, or the one that holds it already: every
        expression is pure, so equal expressions in scope are one variable."""
        for scope in reversed(self.scopes):
            if expr in scope:
                return scope[expr]
        n = self.name()
        self.emit(f"{n} = {expr}")
        self.scopes[-1][expr] = n
        return n

    def fresh(self, expr: str) -> str:
        """A new variable holding ``expr`` (for loop-carried variables)."""
        n = self.name()
        self.emit(f"{n} = {expr}")
        return n

    def const(self, value: np.ndarray) -> _Val:
        """A value written into the code (a literal of the program, or a shape's iota)."""
        value = np.asarray(value)
        if value.size > BIG:
            raise Unsupported(f"a literal array of {value.size} elements")
        flat = [self.constant(x, value.dtype) for x in value.reshape(-1)]
        names = np.array(flat, dtype=object).reshape(value.shape)
        return _Val(names, value.dtype)

    def parameter(self, value: np.ndarray) -> _Val:
        """A float32 or int32 literal of the program, read at run time from ``P`` or ``Q``:
        the car's, the track's and the env's numbers are literals of the traced step, and
        kept out of the source they let one compiled kernel serve every car, track and
        option of the same program."""
        key = (value.dtype.str, value.tobytes())
        if key not in self._slots:
            if value.dtype == np.float32:
                self._slots[key] = f"P[{self.p_size}]"
                self.p_values.append(value.reshape(1))
                self.p_size += 1
            else:
                self._slots[key] = f"Q[{len(self.q_values)}]"
                self.q_values.append(value.reshape(1))
        return _Val(np.array(self.assign(self._slots[key]), object), value.dtype)

    def runtime(self, value: np.ndarray) -> _Val:
        """A constant array of the program, passed at run time: an array of over ``BIG``
        elements as an argument of its own (a table), a smaller float32 one in the
        argument ``P`` (so that one compiled kernel serves every track and car)."""
        value = np.asarray(value)
        if value.dtype != np.float32:
            return self.const(value)
        if value.size > BIG:
            g = f"T{len(self.tables)}"
            self.tables.append(np.ascontiguousarray(value.reshape(-1)))
            return _Val(np.full(value.shape, None, object), value.dtype, table=g)
        off = self.p_size
        self.p_values.append(value.reshape(-1))
        self.p_size += value.size
        names = np.array([self.assign(f"P[{off + j}]") for j in range(value.size)], object).reshape(
            value.shape
        )
        return _Val(
            names, value.dtype, table=f"P[{off}:{off + value.size}]" if value.ndim else None
        )
