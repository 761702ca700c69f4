"""Loading drivers by name: ``qss``, the shipped ``ppo`` / ``sac`` drivers, or a model file."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from agents.qss_driver import QSSDriver

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
ALGOS = ("ppo", "sac")
GENERALIST = "any"  # load_driver("any"): the driver trained on procedural circuits only
GENERALIST_FILE = "ppo_any_track.zip"


class DriverLoadError(ValueError):
    """A driver could not be loaded (missing, corrupt or unknown)."""


def pretrained_path(algo: str, track: str = "seed_sector") -> Path:
    return PRETRAINED_DIR / f"{algo}_{track}.zip"


def _algo_of(path: Path) -> str:
    """The SB3 algorithm a saved model was trained with, from its ``data`` entry."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, OSError) as exc:
        raise DriverLoadError(f"{path}: not a stable-baselines3 model file ({exc})") from None
    policy = data.get("policy_class", {})
    module = policy.get("__module__", "") if isinstance(policy, dict) else ""
    if ".sac." in module:
        return "sac"
    if ".ppo." in module or module.endswith("common.policies"):  # PPO's ActorCriticPolicy
        return "ppo"
    raise DriverLoadError(f"{path}: a {module or 'unknown'} model; only PPO and SAC are supported")


class LearnedDriver:
    """A stable-baselines3 model behind the same ``predict`` protocol as :class:`QSSDriver`.

    A model whose data names an action map (``f1lap_driver``, see :mod:`agents.actions`:
    ``"qss"`` for a command policy of the QSS driver, ``"scaled_steer"``) acts through it,
    so it drives like any other."""

    def __init__(self, model, name: str, path: Path, params=None):
        self.model, self.name, self.path = model, name, path
        self.action_map = getattr(model, "f1lap_driver", "none")
        self.commands = self.action_map == "qss"
        if self.action_map != "none":
            import jax

            from agents.actions import MAPS, env_action
            from f1_env.physics.params import VehicleParams

            if self.action_map not in MAPS:
                raise DriverLoadError(f"{path}: unknown action map {self.action_map!r}")
            vehicle = VehicleParams() if params is None else params
            kind = self.action_map
            self._drive = jax.jit(jax.vmap(lambda o, u: env_action(kind, o, u, vehicle)))

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.action_map == "none":
            return action, state
        obs = np.asarray(observation, np.float32)
        single = obs.ndim == 1
        out = self._drive(
            obs.reshape(-1, obs.shape[-1]),
            np.asarray(action, np.float32).reshape(-1, action.shape[-1]),
        )
        out = np.asarray(out, np.float32)
        return (out[0] if single else out), state


def load_model(path, algo: str | None = None):
    """Load an SB3 model file (PPO or SAC) on the CPU."""
    path = Path(path)
    if not path.is_file():
        raise DriverLoadError(f"model file not found: {path}")
    algo = algo or _algo_of(path)
    import torch

    torch.set_num_threads(1)
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[algo]
    try:
        return cls.load(path, device="cpu")
    except Exception as exc:  # SB3 raises many types for corrupt files
        raise DriverLoadError(f"{path}: could not load as {algo.upper()} ({exc})") from None


def shipped_names() -> list[str]:
    """Names of the shipped drivers (``agents/pretrained/NAME_seed_sector.zip``)."""
    return sorted(
        p.name.removesuffix("_seed_sector.zip") for p in PRETRAINED_DIR.glob("*_seed_sector.zip")
    )


def load_driver(spec: str, track, params=None):
    """``"qss"`` -> :class:`QSSDriver`; ``"ppo"``/``"sac"`` (or another shipped name, e.g.
    ``"ppo_scratch"``) -> the shipped driver for seed_sector; ``"any"`` -> the shipped driver
    trained on procedural circuits (``ppo_any_track.zip``); anything else is read as a model
    file path."""
    if spec == "qss":
        driver = QSSDriver(track, params)
        driver.name = "qss"
        return driver
    if spec == GENERALIST:
        path = PRETRAINED_DIR / GENERALIST_FILE
        if not path.is_file():
            raise DriverLoadError(f"no shipped any-track driver at {path}")
        return LearnedDriver(load_model(path, "ppo"), "ppo_any_track", path, params)
    if spec in ALGOS:
        path = pretrained_path(spec)
        if not path.is_file():
            raise DriverLoadError(
                f"no shipped {spec.upper()} driver at {path}; train one with "
                f"'python train.py --algo {spec}'"
            )
        return LearnedDriver(load_model(path, spec), spec, path, params)
    if spec in shipped_names():
        path = pretrained_path(spec)
        return LearnedDriver(load_model(path), spec, path, params)
    path = Path(spec)
    if path.suffix != ".zip" and not path.exists():
        raise DriverLoadError(f"unknown driver {spec!r}: use qss, ppo, sac or a model .zip path")
    return LearnedDriver(load_model(path), path.stem, path, params)
