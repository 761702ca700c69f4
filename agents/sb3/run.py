"""``train.py --backend sb3``: one stable-baselines3 run and its records.

:func:`run` takes ``train.py``'s checked arguments (:class:`agents.cli.Args`) and the resolved
hyperparameters; what the run writes is in ``train.py``'s docstring. Bad input raises
:class:`RunError` before anything is written.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import random
import sys
import time
from pathlib import Path
from typing import Any

from agents import interrupts
from agents.sb3 import training


class RunError(ValueError):
    """Bad input for an SB3 run (reported in one line, exit code 2)."""


def run(args, cfg: training.TrainConfig, out: Path, versions: dict) -> int:
    """Train ``args.algo`` on ``args.track`` into ``out``; returns the exit status (0 done,
    130 / 143 when a SIGINT / SIGTERM stopped it, after a checkpoint and the record)."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from f1_env.envs.gym_env import F1LapEnv
    from f1_env.envs.sb3 import F1LapSB3VecEnv

    n_envs = args.n_envs or cfg.n_envs
    total = cfg.n_timesteps if args.timesteps is None else args.timesteps

    # --- Seeding: every source of randomness, in one place --------------------------------
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    train_env_seed = args.seed  # training env i: seed + i (its resets continue that stream)
    eval_env_seed = args.eval_seed  # evaluation episode j: eval_seed + j, every evaluation
    model_seed = args.seed  # SB3: torch, action-space sampling (SAC warm-up)
    # ---------------------------------------------------------------------------------------

    try:
        venv = F1LapSB3VecEnv(n_envs, seed=train_env_seed, track=args.track, **cfg.env_kwargs)
        # Its params and spaces serve the evaluations, which roll out the functional core:
        # the XLA step, so that no Numba kernel is built for an env that never steps.
        eval_kwargs = {**cfg.env_kwargs, "randomize_start": True, "step_backend": "xla"}
        eval_env = F1LapEnv(args.track, **eval_kwargs)
    except (TypeError, ValueError) as exc:
        raise RunError(f"{args.config}: bad env_kwargs ({exc})") from None
    train_env = training.ScaleReward(venv, cfg.reward_scale)
    model = _model(args, cfg, train_env, out / "tb", model_seed, n_envs, total)
    warm_start = _warm_start_qss(model, args) if args.warm_start == "qss" else None

    # --- Everything checked: from here on the run writes into --out ------------------------
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"--out {out}: cannot create ({exc.strerror})") from None
    best = _previous_best(out) if args.resume is not None else None
    record = _Record(out, model, _record(args, cfg, out, n_envs, total, versions, best))
    record.doc["qss_lap_time_s"] = float(eval_env.env_params.ref_lap_time_s)
    record.doc["initial_timesteps"] = int(model.num_timesteps)
    record.doc["warm_start"] = warm_start
    evaluator = training.LapEvalCallback(
        eval_env,
        args.eval_freq or sys.maxsize,
        args.eval_episodes,
        eval_env_seed,
        out / "best_model.zip",
        on_eval=record.on_eval,
        best=best,
        verbose=args.verbose,
        at_start=warm_start is not None,
    )
    status = _learn(args, cfg, model, evaluator, record, total, n_envs, out)
    venv.close()
    eval_env.close()
    return status


def _model(args, cfg, train_env, tb_dir: Path, model_seed: int, n_envs: int, total: int):
    """The model to train: the ``--resume`` checkpoint (SAC: with its replay buffer) or a
    fresh one from the hyperparameters."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    cls = training.ALGOS[args.algo]
    if args.resume is None:
        try:
            model = cls(
                env=train_env,
                seed=model_seed,
                device="cpu",
                verbose=args.verbose,
                tensorboard_log=str(tb_dir),
                **cfg.sb3_kwargs(),
            )
        except (TypeError, ValueError, AssertionError, KeyError) as exc:
            raise RunError(f"{args.config}: bad {args.algo} hyperparameters ({exc})") from None
        if cfg.initial_action is not None:
            training.set_initial_action(model, cfg.initial_action)
        return model
    model = _load_checkpoint(cls, args.resume, train_env, tb_dir, args.verbose)
    model.set_random_seed(model_seed)
    if model.num_timesteps >= total:
        raise RunError(
            f"{args.resume} already has {model.num_timesteps} steps; "
            f"--timesteps {total} leaves nothing to train"
        )
    if isinstance(model, OffPolicyAlgorithm):
        _load_replay_buffer(model, args.resume, n_envs)
    return model


def _load_checkpoint(cls, path: Path, venv, tb_dir: Path, verbose: int):
    try:
        return cls.load(path, env=venv, device="cpu", tensorboard_log=str(tb_dir), verbose=verbose)
    except Exception as exc:  # SB3 raises many types for a corrupt or foreign file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RunError(
            f"cannot resume from {path}: not a {cls.__name__} checkpoint for this env ({first})"
        ) from None


def _load_replay_buffer(model, checkpoint: Path, n_envs: int) -> None:
    buffer = training.replay_buffer_path(checkpoint)
    if not buffer.is_file():  # an empty buffer: warm it up again before training
        model.learning_starts = model.num_timesteps + model.learning_starts
        return
    try:
        model.load_replay_buffer(buffer)
    except Exception as exc:
        raise RunError(f"cannot load replay buffer {buffer} ({exc})") from None
    if model.replay_buffer.n_envs != n_envs:
        raise RunError(
            f"replay buffer {buffer} was filled by {model.replay_buffer.n_envs} envs; use "
            f"--n-envs {model.replay_buffer.n_envs}"
        )


def _previous_best(out: Path):
    """Best evaluation recorded by an earlier run in ``out`` (to keep best_model.zip honest)."""
    try:
        best = json.loads((out / "run.json").read_text()).get("best_evaluation")
        return training.LapEvaluation(**best) if best else None
    except (OSError, ValueError, TypeError):
        return None


def _warm_start_qss(model, args) -> dict[str, Any]:
    """Fit the fresh policy to the QSS driver by DAgger; returns the record for run.json."""
    from agents.sb3 import imitation
    from f1_env.envs.qss_driver import QSSDriver
    from f1_env.track import builtin as tracks

    started = time.time()
    track = tracks.get(args.track)

    def log(rec):
        lap = "-" if rec["mean_lap_time_s"] is None else f"{rec['mean_lap_time_s']:.3f} s"
        print(
            f"DAgger round {rec['round']}: {rec['samples']} samples, mse {rec['mse']:.2e}, "
            f"completed {rec['completion_rate']:.0%}, mean lap {lap}",
            flush=True,
        )

    history = imitation.dagger(
        model,
        track,
        QSSDriver(track),
        iterations=args.dagger_rounds,
        episodes=args.dagger_episodes,
        seed=args.seed,
        log=log if args.verbose else None,
    )
    return {
        "method": "dagger",
        "expert": "qss",
        "rounds": history,
        "wall_time_s": round(time.time() - started, 1),
    }


def _record(args, cfg, out: Path, n_envs: int, total: int, versions: dict, best) -> dict:
    """``run.json`` as the run starts."""
    return {
        "run_name": _run_name(args),
        "status": "running",
        "env_id": training.ENV_ID,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "out": str(out),
        "seed": args.seed,
        "n_envs": n_envs,
        "total_timesteps": total,
        "hyperparams": {
            "reward_scale": cfg.reward_scale,
            "env_kwargs": cfg.env_kwargs,
            "initial_action": cfg.initial_action,
            **cfg.model_kwargs,
        },
        "qss_lap_time_s": None,
        "resumed_from": None if args.resume is None else str(args.resume),
        "initial_timesteps": 0,
        "versions": versions,
        "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "warm_start": None,
        "wall_time_s": 0.0,
        "timesteps": 0,
        "last_evaluation": None,
        "best_evaluation": None if best is None else dataclasses.asdict(best),
    }


def _run_name(args) -> str:
    return f"{args.algo}_{args.track}_seed{args.seed}"


class _Record:
    """``run.json``, rewritten (atomically) at each evaluation and at the end."""

    def __init__(self, out: Path, model, doc: dict):
        self.path, self.model, self.doc = out / "run.json", model, doc
        self.started = time.time()

    def write(self, status: str | None = None) -> None:
        doc = self.doc
        if status is not None:
            doc["status"] = status
        doc["wall_time_s"] = round(time.time() - self.started, 1)
        doc["timesteps"] = int(self.model.num_timesteps)
        steps = self.model.num_timesteps - doc["initial_timesteps"]
        doc["steps_per_s"] = round(steps / max(doc["wall_time_s"], 1e-9), 1)
        training.write_json(doc, self.path)

    def on_eval(self, ev, is_best: bool) -> None:
        self.doc["last_evaluation"] = dataclasses.asdict(ev)
        if is_best:
            self.doc["best_evaluation"] = dataclasses.asdict(ev)
        self.write()


def _learn(args, cfg, model, evaluator, record: _Record, total: int, n_envs: int, out: Path):
    """Train to ``total`` env steps with the callbacks, evaluate at the end and save the final
    model; a SIGINT / SIGTERM saves a checkpoint and the record first."""
    run_name = _run_name(args)
    tb_dir = out / "tb"
    callbacks = [training.RaiseIfSignalled(), training.LapStatsCallback(), evaluator]
    if cfg.critic_warmup_steps and args.resume is None:
        callbacks.append(training.CriticWarmup(cfg.critic_warmup_steps, verbose=args.verbose))
    if args.checkpoint_freq:
        callbacks.append(
            training.PeriodicCheckpoint(
                args.checkpoint_freq, out / "checkpoints", run_name, verbose=args.verbose
            )
        )
    record.write()
    print(f"{run_name}: {total - model.num_timesteps} steps on {n_envs} envs -> {out}", flush=True)
    if total == 0:  # the warm start alone
        from stable_baselines3.common.logger import configure

        model.set_logger(configure(str(tb_dir / run_name), ["tensorboard"]))
        evaluator.init_callback(model)
        evaluator.evaluate()
    try:
        if total > 0:
            model.learn(
                total_timesteps=total - model.num_timesteps,
                callback=callbacks,
                tb_log_name=run_name,
                reset_num_timesteps=args.resume is None,
                progress_bar=args.progress_bar,
            )
    except (KeyboardInterrupt, interrupts.Terminated) as exc:
        word = "interrupted" if isinstance(exc, KeyboardInterrupt) else "terminated"
        path = training.PeriodicCheckpoint(1, out / "checkpoints", run_name)
        path.init_callback(model)
        print(f"{word}; saved {path.save()}", file=sys.stderr, flush=True)
        record.write(word)
        return 130 if word == "interrupted" else 143
    if evaluator.last is None or evaluator.last.timesteps != model.num_timesteps:
        evaluator.evaluate()
    training.save_model(model, out / "final_model.zip")
    record.write("finished")
    print(
        f"done in {record.doc['wall_time_s']:.0f} s ({record.doc['steps_per_s']:.0f} steps/s): "
        f"{out / 'final_model.zip'}",
        flush=True,
    )
    return 0
