"""Pieces of SB3 training (``train.py``; the run itself is :mod:`agents.sb3.run`):
hyperparameters, reward scaling, evaluation callbacks (:func:`agents.laps.evaluate`),
checkpoints and atomic file writes.

Hyperparameters live in a YAML file keyed by algorithm, then env id, read by
:mod:`agents.configs` (``base:`` overrides; not rl-baselines3-zoo's format: its own keys and
schedules differ)::

    ppo:
      F1Lap-v0:
        n_envs: 8               # batched envs (one vmap-ed JAX step)
        n_timesteps: 6000000    # default budget [env steps]
        initial_action: [0.0, 0.0, -1.0]  # untrained policy's mean (steer, throttle, brake)
        reward_scale: 10.0      # training reward = env reward x reward_scale
        critic_warmup_steps: 0  # first env steps with the actor frozen (for warm starts)
        env_kwargs: {randomize_start: true}
        policy: MlpPolicy
        learning_rate: 3.0e-4   # or "lin_3.0e-4": linear decay to 0
        policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}, activation_fn: tanh}
        ...                     # any other keyword of the SB3 algorithm

Reward scaling is applied by :class:`ScaleReward` during training only; the saved model acts on
the env's raw observations (no observation normalisation), so it drives any ``F1Lap-v0``.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents import configs, interrupts, laps
from agents.laps import LapEvaluation
from f1_env.util.atomic import replacing

ENV_ID = "F1Lap-v0"
ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC}

# SB3 constructor arguments that train.py sets itself.
_RESERVED = ("self", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model")
# Env keywords a config may set (the track comes from the command line).
ENV_KWARGS = (
    "laps",
    "start_speed_mps",
    "control_hz",
    "physics_hz",
    "reward",
    "randomize_start",
    "max_lap_time_factor",
    "start",
    "crash_forfeit",
)
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The keys of an algorithm's entry that configure the run, not the SB3 constructor."""

    n_envs: int = 8  # batched envs
    n_timesteps: int = 1_000_000  # default training budget [env steps]
    reward_scale: float = 1.0  # training reward = env reward x reward_scale
    env_kwargs: dict = dataclasses.field(default_factory=dict)  # F1LapEnv keywords (no track)
    initial_action: tuple[float, float, float] | None = None  # untrained policy's mean action
    critic_warmup_steps: int = 0  # first env steps with the actor frozen (value/critics learn)

    def check(self) -> None:
        for name in ("n_envs", "n_timesteps", "reward_scale"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} = {value!r}: must be positive")
        if self.critic_warmup_steps < 0:
            raise ValueError(f"critic_warmup_steps = {self.critic_warmup_steps!r}: must be >= 0")
        if self.initial_action is not None and not all(-1 <= a <= 1 for a in self.initial_action):
            raise ValueError(
                f"initial_action = {list(self.initial_action)}: 3 numbers in [-1, 1] "
                "(steer, throttle, brake)"
            )


@dataclasses.dataclass(frozen=True)
class TrainConfig(RunSettings):
    """One algorithm's resolved entry of the hyperparameter file."""

    algo: str = "ppo"
    env_id: str = ENV_ID
    model_kwargs: dict = dataclasses.field(default_factory=dict)  # SB3 keywords, as written

    def sb3_kwargs(self) -> dict[str, Any]:
        """``model_kwargs`` with strings resolved to objects (schedules, activations)."""
        import torch.nn as nn

        kwargs = dict(self.model_kwargs)
        lr = kwargs.get("learning_rate")
        if isinstance(lr, str):
            kwargs["learning_rate"] = linear_schedule(float(lr.removeprefix("lin_")))
        pk = dict(kwargs.get("policy_kwargs") or {})
        if isinstance(pk.get("activation_fn"), str):
            pk["activation_fn"] = {
                "tanh": nn.Tanh,
                "relu": nn.ReLU,
                "elu": nn.ELU,
                "leaky_relu": nn.LeakyReLU,
                "gelu": nn.GELU,
                "silu": nn.SiLU,
            }[pk["activation_fn"]]
        if pk:
            kwargs["policy_kwargs"] = pk
        return kwargs


def linear_schedule(initial: float) -> Callable[[float], float]:
    """Learning rate falling linearly from ``initial`` to 0 over the run (held at 0 past the
    end, where PPO's last rollout can overshoot the budget)."""

    def schedule(progress_remaining: float) -> float:
        return max(progress_remaining, 0.0) * initial

    return schedule


def _allowed_model_keys(algo: str) -> set[str]:
    params = inspect.signature(ALGOS[algo].__init__).parameters
    return {k for k in params if k not in _RESERVED}


def _allowed_policy_keys(algo: str) -> set[str]:
    policy = ALGOS[algo].policy_aliases["MlpPolicy"]
    return {
        k
        for k in inspect.signature(policy.__init__).parameters
        if k not in ("self", "observation_space", "action_space", "lr_schedule")
    }


def load_hyperparams(path: Path, algo: str, env_id: str = ENV_ID) -> TrainConfig:
    """``algo``'s entry for ``env_id`` in ``path`` (:func:`agents.configs.read`), every key
    checked: the run's against :class:`RunSettings`, the rest against the SB3 algorithm's
    and its ``MlpPolicy``'s keyword arguments."""
    entry = configs.read(path, algo, env_id)
    run_keys = configs.field_names(RunSettings)
    entry.reject_unknown(_allowed_model_keys(algo) | run_keys)
    if isinstance(entry.values.get("env_kwargs"), dict):
        entry.reject_unknown(ENV_KWARGS, "env_kwargs")
    run = configs.build(RunSettings, entry)
    model_kwargs = {k: v for k, v in entry.values.items() if k not in run_keys}
    _check_model_kwargs(entry, model_kwargs, algo)
    return TrainConfig(
        **dataclasses.asdict(run), algo=algo, env_id=env_id, model_kwargs=model_kwargs
    )


def _check_model_kwargs(entry: configs.Entry, model_kwargs: dict, algo: str) -> None:
    pk = model_kwargs.get("policy_kwargs") or {}
    if not isinstance(pk, dict):
        raise entry.error("policy_kwargs", "policy_kwargs must be a mapping")
    if pk:
        entry.reject_unknown(_allowed_policy_keys(algo), "policy_kwargs")
    if "activation_fn" in pk and pk["activation_fn"] not in ACTIVATIONS:
        raise entry.error(
            "policy_kwargs.activation_fn",
            f"activation_fn {pk['activation_fn']!r}; known: {', '.join(ACTIVATIONS)}",
        )
    lr = model_kwargs.get("learning_rate", 3e-4)
    if isinstance(lr, str):
        try:
            lr = float(lr.removeprefix("lin_")) if lr.startswith("lin_") else None
        except ValueError:
            lr = None
    if not (isinstance(lr, (int, float)) and not isinstance(lr, bool) and 0 < lr < 1):
        raise entry.error(
            "learning_rate", "learning_rate must be a number in (0, 1) or 'lin_<number>'"
        )


def set_initial_action(model: BaseAlgorithm, action) -> None:
    """Make the untrained policy's mean action ``action`` (steer, throttle, brake in [-1, 1])
    through the bias of its output layer.

    The env maps a pedal action ``a`` to ``(a + 1) / 2``, so a fresh policy (mean 0) holds half
    brake and stops the car; starting from a released brake lets early episodes cover the
    track instead. PPO's Gaussian mean is used as is (the env clips it); SAC's mean passes
    through ``tanh``, so its bias is ``atanh`` of the action (kept inside +-0.95).
    """
    import torch as th

    target = th.as_tensor(action, dtype=th.float32)
    with th.no_grad():
        if isinstance(model, SAC):
            model.actor.mu.bias.copy_(th.atanh(target.clamp(-0.95, 0.95)))
        else:
            model.policy.action_net.bias.copy_(target)


class ScaleReward(VecEnvWrapper):
    """Multiply the rewards by ``scale`` (training only).

    The ``episode`` entries of ``infos`` keep the env's raw return (seconds gained on the
    reference), so the logged ``ep_rew_mean`` reads in the env's own units.
    """

    def __init__(self, venv: VecEnv, scale: float):
        super().__init__(venv)
        self.scale = float(scale)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        return obs, rewards * np.float32(self.scale), dones, infos


# -- evaluation -----------------------------------------------------------------------------


def evaluate_laps(model, env, episodes: int, seed: int, timesteps: int = 0) -> LapEvaluation:
    """``episodes`` deterministic episodes of ``model`` on the track and options of the
    single env ``env`` (:func:`agents.laps.evaluate`); episode ``j`` starts where
    ``env.reset(seed=seed + j)`` does, so every call sees the same starts."""
    env = env.unwrapped
    res = laps.evaluate(model, env.env_params, range(seed, seed + episodes), track=env.track)
    return LapEvaluation.of(res, timesteps)


class LapEvalCallback(BaseCallback):
    """Every ``eval_freq`` env steps, evaluate on ``eval_env`` (see :func:`evaluate_laps`),
    log ``eval/*`` to TensorBoard, print a line, and save the best model so far (by
    :meth:`LapEvaluation.score`) to ``best_path``. ``on_eval(evaluation, is_best)`` is called
    after each evaluation. ``best`` carries the best result of an earlier run when resuming;
    ``at_start`` also evaluates when training starts (a warm-started policy is a candidate)."""

    def __init__(
        self,
        eval_env,
        eval_freq: int,
        episodes: int,
        seed: int,
        best_path: Path,
        on_eval: Callable[[LapEvaluation, bool], None] | None = None,
        best: LapEvaluation | None = None,
        verbose: int = 1,
        at_start: bool = False,
    ):
        super().__init__(verbose)
        self.eval_env, self.eval_freq, self.episodes, self.seed = (
            eval_env,
            eval_freq,
            episodes,
            seed,
        )
        self.at_start = at_start
        self.best_path, self.on_eval = Path(best_path), on_eval
        self.best, self.last = best, None
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        if self.at_start:
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
            self.evaluate()
        return True

    def evaluate(self) -> LapEvaluation:
        ev = evaluate_laps(self.model, self.eval_env, self.episodes, self.seed, self.num_timesteps)
        is_best = self.best is None or ev.score() > self.best.score()
        if is_best:
            self.best = ev
            save_model(self.model, self.best_path)
        self.last = ev
        self.logger.record("eval/lap_completion_rate", ev.completion_rate)
        if ev.mean_lap_time_s is not None:
            self.logger.record("eval/mean_lap_time_s", ev.mean_lap_time_s)
            self.logger.record("eval/best_lap_time_s", ev.best_lap_time_s)
        self.logger.record("eval/mean_return", ev.mean_return)
        self.logger.record("eval/mean_progress", ev.mean_progress)
        self.logger.dump(self.num_timesteps)
        if self.verbose:
            print(ev.summary() + ("  [new best]" if is_best else ""), flush=True)
        if self.on_eval is not None:
            self.on_eval(ev, is_best)
        return ev


def actor_parameters(model: BaseAlgorithm) -> list:
    """The parameters of the policy's action distribution (not the value function/critics)."""
    if isinstance(model, SAC):
        return list(model.actor.parameters())
    return [
        p
        for n, p in model.policy.named_parameters()
        if not n.startswith(("value_net", "mlp_extractor.value_net", "vf_features"))
    ]


class CriticWarmup(BaseCallback):
    """Hold the actor fixed for the first ``steps`` env steps of training, so the value
    function (PPO) or the critics (SAC) learn the warm-started policy's returns before their
    estimates move it; random value estimates would otherwise undo the warm start."""

    def __init__(self, steps: int, verbose: int = 0):
        super().__init__(verbose)
        self.steps, self._until, self._frozen = steps, 0, False

    def _set(self, trainable: bool) -> None:
        for p in actor_parameters(self.model):
            p.requires_grad_(trainable)
        self._frozen = not trainable

    def _on_training_start(self) -> None:
        self._until = self.num_timesteps + self.steps
        if self.steps > 0:
            self._set(False)

    def _on_step(self) -> bool:
        if self._frozen and self.num_timesteps >= self._until:
            self._set(True)
            if self.verbose:
                print(
                    f"critic warm-up done at {self.num_timesteps} steps; actor training", flush=True
                )
        return True

    def _on_training_end(self) -> None:
        if self._frozen:
            self._set(True)


class RaiseIfSignalled(BaseCallback):
    """Stop learning at the next step after a SIGINT or SIGTERM whose exception a
    garbage-collector callback swallowed (:func:`agents.interrupts.raise_if_signalled`)."""

    def _on_step(self) -> bool:
        interrupts.raise_if_signalled()
        return True


class LapStatsCallback(BaseCallback):
    """Log the training episodes' lap completion rate and lap time (last ``window`` episodes)
    as ``rollout/lap_completion_rate`` and ``rollout/lap_time_s``."""

    def __init__(self, window: int = 100):
        super().__init__()
        self.window = window
        self._completed: list[bool] = []
        self._times: list[float] = []

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and "lap_completed" in info:
                self._completed = (self._completed + [bool(info["lap_completed"])])[-self.window :]
                if info["lap_completed"]:
                    self._times = (self._times + [float(info["lap_time_s"])])[-self.window :]
        if self._completed:
            self.logger.record("rollout/lap_completion_rate", float(np.mean(self._completed)))
        if self._times:
            self.logger.record("rollout/lap_time_s", float(np.mean(self._times)))
        return True


class PeriodicCheckpoint(BaseCallback):
    """Every ``save_freq`` env steps save ``{directory}/{prefix}_{steps}_steps.zip``; for an
    off-policy algorithm also its replay buffer as ``..._steps_replay_buffer.pkl``, keeping
    only the newest buffer (each is large)."""

    def __init__(self, save_freq: int, directory: Path, prefix: str, verbose: int = 0):
        super().__init__(verbose)
        self.save_freq, self.directory, self.prefix = save_freq, Path(directory), prefix
        self._next = None
        self._buffer: Path | None = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq
            self.save()
        return True

    def save(self) -> Path:
        path = self.directory / f"{self.prefix}_{self.num_timesteps}_steps.zip"
        save_model(self.model, path)
        if isinstance(self.model, OffPolicyAlgorithm):
            buffer = replay_buffer_path(path)
            save_replay_buffer(self.model, buffer)
            if self._buffer is not None and self._buffer != buffer:
                self._buffer.unlink(missing_ok=True)
            self._buffer = buffer
        if self.verbose:
            print(f"checkpoint: {path}", flush=True)
        return path


def replay_buffer_path(checkpoint: Path) -> Path:
    """Where the replay buffer saved with ``checkpoint`` lives."""
    checkpoint = Path(checkpoint)
    return checkpoint.with_name(checkpoint.stem + "_replay_buffer.pkl")


# -- atomic writes --------------------------------------------------------------------------


def save_model(model: BaseAlgorithm, path: Path) -> None:
    """``model.save`` to a temporary file beside ``path``, then rename it into place."""
    with replacing(path, ".zip") as tmp:
        model.save(tmp)


def save_replay_buffer(model: OffPolicyAlgorithm, path: Path) -> None:
    with replacing(path, ".pkl") as tmp:
        model.save_replay_buffer(tmp)


def write_json(obj: Any, path: Path) -> None:
    """Write ``obj`` as JSON to a temporary file beside ``path``, then rename it into place."""
    with replacing(path, ".json") as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=str) + "\n")
