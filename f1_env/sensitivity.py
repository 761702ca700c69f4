"""Lap-time sensitivities: gradients of the QSS and of the closed-loop lap time.

Two differentiable lap times of a :class:`f1_env.VehicleParams` (``jax.grad`` over the whole
pytree gives the derivative with respect to every float field in one backward pass):

* :func:`f1_env.qss.lap_time` -- the quasi-steady-state lap (see "Gradients" in
  :mod:`f1_env.qss` for how its minima, clips and gear changes are differentiated).
* :func:`closed_loop_lap_time_fn` -- a driver on the functional core (:mod:`f1_env.core`)
  from the standard start to the finish line, as :func:`f1_env.simulate.simulate_lap` runs it.
  The finish time is interpolated within the control step (``core.step``), so it moves
  smoothly with the parameters.

Helpers: :func:`parameter_names` (one ``"group.field"`` or ``"group.field[i]"`` per float
element), :func:`gradient_table` (a gradient pytree as a flat dict), :func:`central_differences`
(float64 checks, all perturbations in one batched call) and :func:`with_values`.

What a derivative means here: ``dT/dp`` [s per unit of p]; ``dT/dp * p`` is the lap time
change [s] per 100 % change of ``p`` at first order (the "relative sensitivity").
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from f1_env import core, qss, rollout
from f1_env.params import VehicleParams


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
    """``params`` with elements set by name (``"aero.drag_area_m2"``, ``"powertrain.gear_ratios[2]"``);
    validated like :meth:`VehicleParams.replace`."""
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


def central_differences(fn: Callable[[VehicleParams], jax.Array], params: VehicleParams,
                        names=None, rel_steps=(1e-4,), abs_step: float = 1e-6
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
    return {name: [float(fd[k * n + j]) for k in range(len(rel_steps))]
            for j, (name, _, _) in enumerate(elements)}


# ----------------------------------------------------------------------------------------------
# Closed-loop lap time
# ----------------------------------------------------------------------------------------------


def closed_loop_lap_time_fn(track, make_policy: Callable[[VehicleParams], Callable],
                            params: VehicleParams | None = None, *,
                            follow_reference: bool = True, control_hz: float = 50.0,
                            physics_hz: float = 200.0, max_lap_time_factor: float = 1.5,
                            dtype=None) -> Callable[[VehicleParams], jax.Array]:
    """A pure function ``params -> lap time [s]`` of a driver on ``track``; ``jit``/``grad``-able.

    The run is :func:`f1_env.simulate.simulate_lap`'s: the standard start, one lap, the same
    control and physics rates, as one ``lax.scan`` of ``core.step`` of fixed length
    (``max_lap_time_factor`` x the QSS lap time of ``params``); once the episode ends the state
    is frozen, so the final time is the finish time, interpolated within the control step. A
    run that does not complete the lap (off track, spun, time limit) returns NaN.

    Args:
      track: a :class:`f1_env.track.Track`.
      make_policy: ``params -> policy``, ``policy(obs) -> action`` a pure JAX function, e.g.
        ``lambda p: QSSDriver(track, p).jax_policy``. It is called with the parameters being
        differentiated, so a driver that knows the car (the QSS driver's envelope) moves with
        them; pass a fixed policy (``lambda p: policy``) to hold the driver fixed.
      params: the car that fixes the run's structure (start speed, number of steps); default
        ``VehicleParams()``.
      follow_reference: True (default): the QSS reference in the observation is rebuilt from
        the differentiated parameters (the driver targets the new car's reference, as a
        re-simulation with ``QSSDriver(track, new_params)`` does). False: it stays that of
        ``params`` (a driver that keeps its old targets).
      dtype: float dtype of the run (default JAX's default float; use float64 for checks).
    """
    params = VehicleParams() if params is None else params
    dtype = dtype or jnp.asarray(0.0).dtype
    base = core.make_params(track, params, control_hz=control_hz, physics_hz=physics_hz,
                            max_lap_time_factor=max_lap_time_factor, dtype=dtype)
    max_steps = rollout.max_steps(base)
    key = jax.random.PRNGKey(0)

    def lap_time(p: VehicleParams):
        env = dataclasses.replace(base, vehicle=p)
        if follow_reference:
            prof = qss.speed_profile(track, p, dtype=dtype)
            env = dataclasses.replace(env, ref_speed_mps=prof.speed_mps, ref_time_s=prof.time_s,
                                      ref_lap_time_s=prof.lap_time_s)
        policy = make_policy(p)
        _, final, _ = rollout.run(lambda _, obs: policy(obs), None, key, env, max_steps)
        done = final.reason == core.LAP_COMPLETED
        return jnp.where(done, final.time_s, jnp.nan)

    return lap_time
