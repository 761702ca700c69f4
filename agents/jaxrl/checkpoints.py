"""``checkpoint.npz``: a JAX run's whole training state (every seed's, SAC's replay buffers
included) and what the run had recorded, for ``--resume``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from f1_env.util.atomic import replacing

BACKEND = "jax"


class CheckpointError(ValueError):
    """A file that is not a jax-backend checkpoint."""


def save_checkpoint(path: Path, state, meta: dict) -> None:
    """Write the leaves of ``state`` and ``meta`` (JSON) to ``path``, replacing it at once."""
    import jax

    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(state)]
    with replacing(path, ".npz") as tmp:
        np.savez(
            tmp, meta=np.asarray(json.dumps(meta)), **{f"leaf_{i}": x for i, x in enumerate(leaves)}
        )


def load_checkpoint(path: Path):
    """(meta, leaves) of a ``checkpoint.npz`` written by :func:`save_checkpoint`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            leaves = [z[f"leaf_{i}"] for i in range(len(z.files) - 1)]
    except (OSError, ValueError, KeyError) as exc:
        raise CheckpointError(
            f"cannot resume from {path}: not a jax-backend checkpoint ({type(exc).__name__})"
        ) from None
    if meta.get("backend") != BACKEND:
        raise CheckpointError(f"cannot resume from {path}: not a jax-backend checkpoint")
    return meta, leaves


def restore(template, leaves):
    """``template``'s pytree with a checkpoint's ``leaves`` in it."""
    import jax

    treedef = jax.tree_util.tree_structure(template)
    if treedef.num_leaves != len(leaves):
        raise CheckpointError(
            f"the checkpoint holds {len(leaves)} arrays; this run's state has {treedef.num_leaves}"
        )
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in leaves])


def intact(state) -> bool:
    """Whether every array of ``state`` is still there (not donated to a jitted call)."""
    import jax

    return not any(
        getattr(x, "is_deleted", lambda: False)() for x in jax.tree_util.tree_leaves(state)
    )
