"""Loading drivers by name: ``qss``, the shipped ``ppo`` / ``sac`` drivers, or a model file."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

from f1_env.envs.qss_driver import QSSDriver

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


ENV_RECORD = "f1lap_env"  # the zip's data entry naming the env a model drives


def env_record(env_id: str, env_kwargs: dict | None = None) -> dict:
    """What a model zip records of the env it drives: ``{"env_id", "env_kwargs"}``, checked
    (an unknown id or interface option is a ValueError naming it)."""
    import f1_env._registration as _registration

    known = (_registration.ENV_ID, *_registration.INTERFACE_IDS)
    if env_id not in known:
        raise ValueError(f"env_id = {env_id!r}: one of {', '.join(known)}")
    env_kwargs = dict(env_kwargs or {})
    if "action_repeat" in env_kwargs:
        if env_id == _registration.ENV_ID:
            raise ValueError(f"env_kwargs: {env_id} takes no action_repeat")
        from f1_env.envs import interfaces

        interfaces.check_action_repeat(env_kwargs["action_repeat"], "env_kwargs.action_repeat")
    return {"env_id": env_id, "env_kwargs": env_kwargs}


def interface_of(record: dict) -> tuple[str, int]:
    """(interface, action_repeat) of an env record."""
    import f1_env._registration as _registration
    from f1_env.envs import interfaces

    name = _registration.INTERFACE_IDS.get(record["env_id"], "controls")
    repeat = record["env_kwargs"].get("action_repeat", interfaces.get(name).action_repeat)
    return name, int(repeat)


def read_env_record(model, path: Path) -> dict:
    """The env a loaded model drives: its zip's ``f1lap_env`` entry, else the ``env_id`` /
    ``env_kwargs`` of the JSON record beside it, else plain ``F1Lap-v0`` (a model trained on
    it by any SB3 tool)."""
    rec = getattr(model, ENV_RECORD, None)
    if rec is None and path.with_suffix(".json").is_file():
        try:
            side = json.loads(path.with_suffix(".json").read_text())
        except (OSError, json.JSONDecodeError):
            side = {}
        if isinstance(side, dict) and "env_id" in side:
            rec = {"env_id": side["env_id"], "env_kwargs": side.get("env_kwargs") or {}}
    if rec is None and getattr(model, "f1lap_driver", "none") != "none":
        raise DriverLoadError(
            f"{path}: exported for a private action map ({model.f1lap_driver!r}) and no env "
            "record; re-export it with env_id and env_kwargs (agents.drivers.save_with_env)"
        )
    try:
        return env_record(**rec) if rec is not None else env_record("F1Lap-v0")
    except (TypeError, ValueError) as exc:
        raise DriverLoadError(f"{path}: bad env record {rec!r} ({exc})") from None


def save_with_env(model, path, env_id: str, env_kwargs: dict | None = None) -> None:
    """Save an SB3 ``model`` to ``path`` with the env it drives in its data (``f1lap_env``),
    so that :func:`load_driver` and the benchmark build that env."""
    setattr(model, ENV_RECORD, env_record(env_id, env_kwargs))
    if hasattr(model, "f1lap_driver"):
        del model.f1lap_driver
    model.save(path)


class LearnedDriver:
    """A stable-baselines3 model and the env it drives (``env_id``, ``env_kwargs``).

    ``predict`` is the model's own: its action is that env's (for ``F1LapCommands-v0`` a
    command to the QSS driver). ``interface`` and ``action_repeat`` say how a decision becomes
    the controls, which :func:`f1_env.envs.simulate.simulate_lap` and the benchmark apply as
    the env does."""

    def __init__(self, model, name: str, path: Path, record: dict | None = None):
        self.model, self.name, self.path = model, name, path
        self.env = record if record is not None else read_env_record(model, path)
        self.env_id, self.env_kwargs = self.env["env_id"], self.env["env_kwargs"]
        self.interface, self.action_repeat = interface_of(self.env)

    def check_env(self, env_id: str) -> None:
        """A DriverLoadError in one line if this model is run on another env than its own."""
        if env_id != self.env_id:
            raise DriverLoadError(
                f"{self.path}: this model drives {self.env_id} {self.env_kwargs or ''}, not "
                f"{env_id}: its actions mean {self.interface!r} (f1_env.envs.interfaces)"
            )

    def make_env(self, **overrides):
        """``gymnasium.make(env_id, **env_kwargs, **overrides)``: the env this model drives."""
        import gymnasium as gym

        import f1_env  # noqa: F401  (registers the ids)

        return gym.make(self.env_id, **{**self.env_kwargs, **overrides})

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )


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


def load_driver(spec: str, track, params=None, *, env_id: str | None = None):
    """``"qss"`` -> :class:`QSSDriver`; ``"ppo"``/``"sac"`` (or another shipped name, e.g.
    ``"ppo_scratch"``) -> the shipped driver for seed_sector; ``"any"`` -> the shipped driver
    trained on procedural circuits (``ppo_any_track.zip``); anything else is read as a model
    file path. ``params`` is the car of the QSS driver (a learned driver's car is its env's).
    With ``env_id``, a learned driver whose zip records another env is a DriverLoadError
    naming both (:meth:`LearnedDriver.check_env`)."""
    driver = _load(spec, track, params)
    if env_id is not None and isinstance(driver, LearnedDriver):
        driver.check_env(env_id)
    return driver


def _load(spec: str, track, params):
    if spec == "qss":
        driver = QSSDriver(track, params)
        driver.name = "qss"
        return driver
    if spec == GENERALIST:
        path = PRETRAINED_DIR / GENERALIST_FILE
        if not path.is_file():
            raise DriverLoadError(f"no shipped any-track driver at {path}")
        return LearnedDriver(load_model(path, "ppo"), "ppo_any_track", path)
    if spec in ALGOS:
        path = pretrained_path(spec)
        if not path.is_file():
            raise DriverLoadError(
                f"no shipped {spec.upper()} driver at {path}; train one with "
                f"'python train.py --algo {spec}'"
            )
        return LearnedDriver(load_model(path, spec), spec, path)
    if spec in shipped_names():
        path = pretrained_path(spec)
        return LearnedDriver(load_model(path), spec, path)
    path = Path(spec)
    if path.suffix != ".zip" and not path.exists():
        raise DriverLoadError(f"unknown driver {spec!r}: use qss, ppo, sac or a model .zip path")
    return LearnedDriver(load_model(path), path.stem, path)
