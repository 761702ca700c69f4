"""The env's state in one vector: the packed step and reset of the functional core
(one buffer in, one out: one device-to-host copy per step), the backend that runs the
single env's step, and the end-of-episode info read back from the packed state."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from f1_env.envs import core, programs
from f1_env.envs.simulate import lap_results
from f1_env.track import data as trackdata

# Scalars returned by the jitted step in one array (one device-to-host copy per step).
PACK = (
    "reward",
    "terminated",
    "truncated",
    "reason",
    "time_s",
    "s_m",
    "speed_mps",
    "ax_mps2",
    "ay_mps2",
    "engine_rpm",
    "gear",
    "steer_rad",
    "throttle",
    "brake",
    "slip_ratio_rear",
)


class Flat:
    """One float array <-> EnvState. Every jitted call takes and returns one buffer: with
    XLA on the CPU each extra buffer costs about as much as the physics of a step."""

    def __init__(self, env_params):
        # The layout from the state's shapes alone (nothing computed, nothing compiled).
        key = jax.ShapeDtypeStruct((2,), np.uint32)
        on_device = jax.device_put(env_params)  # host (NumPy) leaves cannot take a traced index
        state = jax.eval_shape(lambda k: core.reset(k, on_device)[1], key)
        unravel = []

        def ravel(state):
            flat, fn = jax.flatten_util.ravel_pytree(state)
            unravel.append(fn)
            return flat

        self.size = jax.eval_shape(ravel, state).shape[0]
        self._unravel = unravel[0]
        # Where each top-level field of EnvState lies in the vector (ravel_pytree's order).
        self._slices, start = {}, 0
        for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
            size = int(np.prod(leaf.shape, dtype=int))
            name = path[0].name
            first = self._slices.get(name, slice(start, start))
            self._slices[name] = slice(first.start, start + size)
            start += size

    def field(self, flat, name: str) -> np.ndarray:
        """One top-level field of the state in a (host) vector, as numpy, no JAX call: the
        episode's end reads its splits and reason so, at every episode end."""
        return np.asarray(flat)[self._slices[name]]

    def pack(self, state):
        return jax.flatten_util.ravel_pytree(state)[0]

    def unpack(self, flat):
        return self._unravel(flat)


def packed_step(env_params, flat: Flat):
    """(state vector, action) -> one vector [obs | state | PACK scalars | reward parts]."""

    def fn(state_vec, action):
        state = flat.unpack(state_vec)
        obs, state, reward, term, trunc, info = core.step(None, state, action, env_params)
        vals = dict(info, reward=reward, terminated=term, truncated=trunc)
        pack = jnp.stack([jnp.asarray(vals[k], obs.dtype) for k in PACK])
        parts = jnp.stack([info[k] for k in sorted(info) if k.startswith("reward_")])
        return jnp.concatenate(
            [obs, flat.pack(state).astype(obs.dtype), pack, parts.astype(obs.dtype)]
        )

    return fn


def packed_reset(env_params, flat: Flat):
    def fn(key):
        obs, state = core.reset(key, env_params)
        return jnp.concatenate([obs, flat.pack(state).astype(obs.dtype)])

    return fn


def one_env_params(env_params):
    """``env_params`` with the track's and the reference's lookup arrays held in chunks of
    512 bytes (:class:`f1_env.track.data.ChunkedArray`), for one env's jitted step: no
    buffer of the program is then over 512 bytes, and XLA's CPU runtime runs its ~330
    kernels one after another on the calling thread instead of handing them between the
    threads of its pool (``benchmarks/step_profile.py``). The values looked up are the
    same; the batched paths keep the plain arrays (each lookup reads every chunk)."""
    chunk = trackdata.ChunkedArray.of
    return dataclasses.replace(
        env_params,
        track=trackdata.chunked(env_params.track),
        ref_speed_mps=chunk(env_params.ref_speed_mps),
        ref_time_s=chunk(env_params.ref_time_s),
    )


STEP_BACKENDS = ("auto", "numba", "xla")


def numba_step(env_params, flat: Flat, required: bool):
    """One env's packed step compiled by :mod:`f1_env.accel.jaxpr_numba` from the same JAX
    program (one machine-code function instead of XLA's few hundred kernels), or ``None``
    when Numba is missing or the program has an operation it cannot write (unless
    ``required``: then the error). The program written for these params before is loaded,
    not traced again (:mod:`f1_env.envs.programs`).

    Unless ``required``, a kernel whose machine code is not built yet is built in another
    process: then a :class:`KernelBuild`, whose ``ready()`` gives the step once it is."""
    try:
        from f1_env.accel import jaxpr_numba, kernels

        args = np.zeros(flat.size, np.float32), np.zeros(3, np.float32)
        program = programs.numba_program(
            "step", lambda: packed_step(env_params, flat), args, programs.params_key(env_params)
        )
        if not required and not kernels.is_built(program):
            poll = kernels.build_elsewhere(program)
            if poll is not None:
                return KernelBuild(program, poll)
        return jaxpr_numba.compiled(program)
    except ImportError as err:
        if required:
            raise gym.error.DependencyNotInstalled(
                f"step_backend = 'numba' needs numba: pip install numba ({err})"
            ) from None
    except NotImplementedError:
        if required:
            raise
    except Exception as err:  # Numba could not compile what was written: keep XLA's step
        from numba.core.errors import NumbaError

        if required or not isinstance(err, NumbaError):
            raise
        _warn_not_compiled(err)
    return None


def _warn_not_compiled(err) -> None:
    gym.logger.warn(
        f"step_backend='auto': the Numba kernel did not compile ({type(err).__name__}); "
        "stepping with XLA"
    )


class KernelBuild:
    """A Numba step whose machine code another process is building
    (:func:`f1_env.accel.kernels.build_elsewhere`)."""

    def __init__(self, program, poll):
        self.program, self._poll, self.failed = program, poll, False

    def ready(self):
        """The step once its machine code is built (loading it takes about a second), else
        None; ``failed`` turns True when the build failed (the env keeps XLA's step)."""
        state = self._poll()
        if state is None:
            return None
        if state:
            from f1_env.accel import jaxpr_numba

            try:
                return jaxpr_numba.compiled(self.program)
            except Exception as err:  # noqa: BLE001 - any failure keeps XLA's step
                _warn_not_compiled(err)
        self.failed = True
        return None


def pooled(stacked, flat: Flat):
    """The packed (step, reset) of a pool: ``packed_step`` / ``packed_reset`` with the track
    index ``k`` as a last argument, taking track ``k``'s params of ``stacked`` inside the
    program (one compiled program for every track of the pool)."""

    def step(state_vec, action, k):
        return packed_step(core.params_of(stacked, k), flat)(state_vec, action)

    def reset(key, k):
        return packed_reset(core.params_of(stacked, k), flat)(key)

    return step, reset


NON_FINITE_ERROR = (
    "the physics state became non-finite (NaN/inf); the episode was ended and the last finite "
    "state kept"
)


def episode_info(split_times_s, reason_code, env_params) -> dict[str, Any]:
    """End-of-episode info from the sector split times and the termination reason."""
    laps_t, sectors = lap_results(np.asarray(split_times_s), env_params.laps)
    reason = core.REASONS[int(reason_code)]
    completed = reason == "lap_completed"
    info = {
        "lap_completed": completed,
        "lap_time_s": laps_t[0] if completed and laps_t else None,
        "lap_times_s": laps_t,
        "sector_times_s": sectors,
        "qss_lap_time_s": float(env_params.ref_lap_time_s),
    }
    if reason == "non_finite":
        info["error"] = NON_FINITE_ERROR
    return info


def reward_names(env_params) -> list[str]:
    return (
        ["reward_crash", "reward_ref_time", "reward_time"]
        if (env_params.reward == "qss_delta")
        else ["reward_crash", "reward_progress"]
    )
