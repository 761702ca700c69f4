"""A JAX run over several processes (``jax.distributed``): data parallel over the env batch.

Every process runs the same program on the global device mesh (:func:`agents.jaxrl.ppo.
shard_envs` lays the env batch over ``jax.devices()``, every process's), so each steps its
shard of the envs and the gradients are averaged over all of them by XLA's collectives (Gloo
between CPU processes, NCCL between GPUs). The networks and their optimiser are replicated:
every process holds the same values, so every process takes the same decisions (when to
evaluate, which model is best). Process 0 writes the run folder; the others write nothing.

The processes find each other through ``--coordinator-address`` / ``--num-processes`` /
``--process-id``, else the environment: ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES`` and
``JAX_PROCESS_ID``, or a SLURM job step (``srun``), whose tasks JAX finds by itself. With none
of these the run is one process, as before.
"""

from __future__ import annotations

import os

import numpy as np


class DistributedError(ValueError):
    """A multi-process set-up that cannot work; the message names the argument."""


def wanted(coordinator: str | None, num_processes: int | None) -> bool:
    """Whether this process is one of several: flags, JAX's variables or a SLURM step of
    more than one task."""
    if coordinator or num_processes not in (None, 1):
        return True
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    return int(os.environ.get("SLURM_NTASKS", "1") or 1) > 1 and "SLURM_STEP_ID" in os.environ


def initialize(coordinator: str | None, num_processes: int | None, process_id: int | None):
    """Join the other processes (before any JAX computation). CPU processes exchange their
    collectives through Gloo unless ``JAX_CPU_COLLECTIVES_IMPLEMENTATION`` says otherwise."""
    import jax

    env = os.environ
    if num_processes is None:
        num_processes = _int_env("JAX_NUM_PROCESSES")
    process_id = process_id if process_id is not None else _int_env("JAX_PROCESS_ID")
    if num_processes is not None and num_processes < 1:
        raise DistributedError(f"--num-processes {num_processes}: at least 1")
    if process_id is not None and num_processes is not None and not 0 <= process_id < num_processes:
        raise DistributedError(f"--process-id {process_id}: 0 ... {num_processes - 1}")
    in_slurm = "SLURM_STEP_ID" in env
    if not (coordinator or env.get("JAX_COORDINATOR_ADDRESS") or in_slurm):
        raise DistributedError(
            "several processes need process 0's address: --coordinator-address HOST:PORT "
            "(or JAX_COORDINATOR_ADDRESS)"
        )
    if "JAX_CPU_COLLECTIVES_IMPLEMENTATION" not in env:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(coordinator or None, num_processes, process_id)
    except (RuntimeError, ValueError) as exc:
        raise DistributedError(f"jax.distributed.initialize: {exc}".splitlines()[0]) from None


def _int_env(name: str) -> int | None:
    value = os.environ.get(name)
    if value in (None, ""):
        return None
    try:
        return int(value)
    except ValueError:
        raise DistributedError(f"{name}={value!r}: an integer") from None


def writer() -> bool:
    """Whether this process writes the run folder (process 0)."""
    import jax

    return jax.process_index() == 0


def to_host(tree):
    """``tree`` as NumPy arrays, every process's part included: a replicated array from this
    process's copy, a sharded one gathered from all (a collective: every process calls it at
    the same point)."""
    import jax

    def one(x):
        if not isinstance(x, jax.Array) or x.is_fully_addressable:
            return np.asarray(jax.device_get(x))
        if x.sharding.is_fully_replicated:
            return np.asarray(x.addressable_data(0))
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))

    return jax.tree_util.tree_map(one, tree)
