"""Lap-time sensitivities: gradients of the QSS and of the closed-loop lap time.

Two differentiable lap times of a :class:`f1_env.VehicleParams` (``jax.grad`` over the whole
pytree gives the derivative with respect to every float field in one backward pass):

* :func:`f1_env.reference.qss.lap_time` -- the quasi-steady-state lap (see "Gradients" in
  :mod:`f1_env.reference.qss` for how its minima, clips and gear changes are differentiated).
* :func:`f1_env.envs.closed_loop.closed_loop_lap_time_fn` -- a driver on the functional core
  from the standard start to the finish line (it lives with the environment, above this layer).

Helpers: :func:`parameter_names` (one ``"group.field"`` or ``"group.field[i]"`` per float
element), :func:`gradient_table` (a gradient pytree as a flat dict), :func:`central_differences`
(float64 checks, all perturbations in one batched call) and :func:`with_values`.

What a derivative means here: ``dT/dp`` [s per unit of p]; ``dT/dp * p`` is the lap time
change [s] per 100 % change of ``p`` at first order (the "relative sensitivity").
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics.params import VehicleParams

# ----------------------------------------------------------------------------------------------
# Flat views of the parameter pytree
# ----------------------------------------------------------------------------------------------


def _elements(params: VehicleParams):
    """(name, field key, index or None) for every float element, in pytree-leaf order."""
    out = []
    for key, value in params.flat().items():
        shape = np.shape(value)
        if shape == ():
            out.append((key, key, None))
        else:
            for i in range(int(np.prod(shape))):
                out.append((f"{key}[{i}]", key, i))
    return out


def parameter_names(params: VehicleParams | None = None) -> list[str]:
    """``"group.field"`` (scalars) and ``"group.field[i]"`` (array elements), leaf order.

    Every field of :class:`VehicleParams` is a float (the number of gears is the length of
    ``gear_ratios``, not a field), so this is the full list of differentiable parameters.
    """
    return [name for name, _, _ in _elements(VehicleParams() if params is None else params)]


def gradient_table(grads: VehicleParams) -> dict[str, float]:
    """A gradient (or any parameter pytree) as ``{name: float}``, names as in
    :func:`parameter_names`."""
    flat = grads.flat()
    out = {}
    for name, key, i in _elements(grads):
        value = np.asarray(flat[key], dtype=float)
        out[name] = float(value if i is None else value.reshape(-1)[i])
    return out


def with_values(params: VehicleParams, values: dict[str, float]) -> VehicleParams:
    """``params`` with elements set by name (``"aero.drag_area_m2"``,
    ``"powertrain.gear_ratios[2]"``); validated like :meth:`VehicleParams.replace`."""
    fields: dict[str, np.ndarray | float] = {}
    elements = {name: (key, i) for name, key, i in _elements(params)}
    flat = params.flat()
    for name, v in values.items():
        if name not in elements:
            raise ValueError(f"unknown parameter {name!r}; see parameter_names()")
        key, i = elements[name]
        if i is None:
            fields[key] = v
        else:
            arr = fields.get(key)
            if arr is None:
                arr = np.array(flat[key], dtype=float)
            arr.reshape(-1)[i] = v
            fields[key] = arr
    return params.replace(**fields)


def central_differences(
    fn: Callable[[VehicleParams], jax.Array],
    params: VehicleParams,
    names=None,
    rel_steps=(1e-4,),
    abs_step: float = 1e-6,
) -> dict[str, list[float]]:
    """Central finite differences ``(fn(p + h) - fn(p - h)) / 2h`` for each named element, one
    per relative step: ``{name: [fd at rel_steps[0], ...]}``.

    ``h = rel_step * |p|``, or ``abs_step`` where ``p`` is zero. All ``2 n`` perturbed parameter
    sets of all steps go through one ``jax.vmap(fn)`` call, so ``fn`` is compiled once. Use
    float64 parameters (and ``jax_enable_x64``): lap times of ~50 s leave float32 only ~1e-5 s
    of resolution.
    """
    elements = [e for e in _elements(params) if names is None or e[0] in set(names)]
    leaves, treedef = jax.tree_util.tree_flatten(params)
    keys = list(params.flat())  # leaf order == field order
    base = [np.asarray(x, dtype=float) for x in leaves]
    rows = []  # (leaf, flat index, value)
    steps = []
    for rel in rel_steps:
        for _, key, i in elements:
            leaf = keys.index(key)
            x0 = float(base[leaf].reshape(-1)[0 if i is None else i])
            h = rel * abs(x0) if x0 != 0.0 else abs_step
            steps.append(h)
            rows += [(leaf, 0 if i is None else i, x0 + h), (leaf, 0 if i is None else i, x0 - h)]
    batch = [np.repeat(b[None], len(rows), axis=0) for b in base]
    for r, (leaf, i, v) in enumerate(rows):
        flat = batch[leaf][r].reshape(-1)
        flat[i] = v
        batch[leaf][r] = flat.reshape(base[leaf].shape)
    dtype = jnp.asarray(leaves[0]).dtype
    stacked = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(b, dtype) for b in batch])
    values = np.asarray(jax.jit(jax.vmap(fn))(stacked), dtype=float)
    fd = (values[0::2] - values[1::2]) / (2.0 * np.asarray(steps))
    n = len(elements)
    return {
        name: [float(fd[k * n + j]) for k in range(len(rel_steps))]
        for j, (name, _, _) in enumerate(elements)
    }
