"""The on-disk cache of solved laps, keyed by the track, the parameters and the options."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from f1_env.ocp.model import CACHE_VERSION
from f1_env.ocp.result import OptimalLap
from f1_env.util import jax_cache
from f1_env.util.atomic import replacing


def cache_dir() -> Path:
    """Where OCP results are cached: ``$F1LAP_CACHE_DIR/optimal`` or ``~/.cache/f1lap/optimal``."""
    return jax_cache.cache_root() / "optimal"


def cache_key(track, params, options) -> str:
    h = hashlib.sha256()
    h.update(
        json.dumps(
            {
                "version": CACHE_VERSION[options.get("model", "axle")],
                "closed": bool(track.closed),
                "start": getattr(track, "start_speed_mps", None),
                "options": options,
            },
            sort_keys=True,
            default=str,
        ).encode()
    )
    zones = track.drs_zone_grid() if hasattr(track, "drs_zone_grid") else None
    arrays = (track.curvature_1pm, track.half_width_left_m, track.half_width_right_m)
    for arr in arrays + (() if zones is None else (zones,)):
        h.update(np.ascontiguousarray(np.asarray(arr, np.float64)).tobytes())
    h.update(np.float64(track.length_m).tobytes())
    for name, value in params.flat().items():
        h.update(name.encode())
        h.update(np.ascontiguousarray(np.asarray(value, np.float64)).tobytes())
    return h.hexdigest()[:24]


def cache_load(folder: Path, key: str) -> OptimalLap | None:
    meta_path, arr_path = folder / f"{key}.json", folder / f"{key}.npz"
    try:
        meta = json.loads(meta_path.read_text())
        with np.load(arr_path) as data:
            arrays = {k: np.asarray(data[k]) for k in OptimalLap._ARRAYS}
        return OptimalLap(**meta, **arrays)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def cache_store(folder: Path, key: str, lap: OptimalLap) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with replacing(folder / f"{key}.npz", suffix=".npz") as tmp:
            np.savez(tmp, **{k: getattr(lap, k) for k in OptimalLap._ARRAYS})
        with replacing(folder / f"{key}.json") as tmp:
            Path(tmp).write_text(json.dumps(lap._meta(), indent=1, default=_json_default))
    except OSError:
        pass  # a read-only cache is not an error: the result is still returned


def _json_default(x: Any):
    if isinstance(x, (np.generic,)):
        return x.item()
    raise TypeError(type(x).__name__)
