"""The ``train.py`` command: typed arguments, their checks, seeds, and the SB3 and JAX runs.

The script's docstring says what a run writes; the training helpers are
:mod:`agents.sb3.training` (SB3), :mod:`agents.sb3.imitation` (DAgger) and :mod:`agents.jaxrl.run`.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import random
import sys
import time
import typing
from pathlib import Path
from typing import Any

from agents import interrupts

ROOT = Path(__file__).resolve().parents[1]  # the repository (runs/, agents/*.yaml)
DESCRIPTION = "Train a PPO or SAC driver on F1Lap-v0."


@dataclasses.dataclass
class Args:
    """Command-line arguments of ``train.py``."""

    algo: str = dataclasses.field(
        metadata={"help": "algorithm: ppo or sac", "choices": ("ppo", "sac")}
    )
    backend: str = dataclasses.field(
        default="sb3",
        metadata={
            "help": "sb3: stable-baselines3 on torch, stepping F1LapSB3VecEnv; jax: PPO trained "
            "end to end in JAX on the vmapped functional core (agents.jaxrl.ppo)",
            "choices": ("sb3", "jax"),
        },
    )
    seeds: list[int] | None = dataclasses.field(
        default=None,
        metadata={
            "help": "jax backend: train these seeds side by side in one program (one sub-folder "
            "seed_<k> each); default: --seed",
            "nargs": "+",
        },
    )
    track: str = dataclasses.field(
        default="seed_sector",
        metadata={
            "help": "track name: seed_sector, gp_circuit, short_circuit, a real circuit "
            "(f1_env.track.builtin.circuit_names()) or random_<seed>"
        },
    )
    timesteps: int | None = dataclasses.field(
        default=None,
        metadata={
            "help": "total training budget [env steps], counting a resumed checkpoint's steps "
            "(default: the config's n_timesteps)"
        },
    )
    n_envs: int | None = dataclasses.field(
        default=None,
        metadata={"help": "number of batched training envs (default: the config's n_envs)"},
    )
    seed: int = dataclasses.field(
        default=0,
        metadata={
            "help": "seed of python, numpy, torch and the training envs (env i gets seed + i)"
        },
    )
    out: Path | None = dataclasses.field(
        default=None,
        metadata={"help": "output directory (default: runs/{algo}_{track}_seed{seed})"},
    )
    config: Path | None = dataclasses.field(
        default=None,
        metadata={
            "help": "hyperparameter YAML, keyed by algorithm then env id (default: "
            "agents/configs/sb3.yaml, agents/configs/sb3_dagger_finetune.yaml with "
            "--warm-start qss, "
            "agents/configs/ppo.yaml or agents/configs/sac_seed_sector.yaml with --backend jax)"
        },
    )
    warm_start: str = dataclasses.field(
        default="none",
        metadata={
            "help": "qss: before RL, fit the policy to the QSS driver by DAgger "
            "(agents.sb3.imitation);"
            " none: RL from a fresh policy",
            "choices": ("none", "qss"),
        },
    )
    dagger_rounds: int = dataclasses.field(
        default=6,
        metadata={"help": "DAgger rounds of the QSS warm start (round 0 is plain cloning)"},
    )
    dagger_episodes: int = dataclasses.field(
        default=32, metadata={"help": "randomized-start episodes recorded per DAgger round"}
    )
    init: Path | None = dataclasses.field(
        default=None,
        metadata={
            "help": "jax backend: start from this SB3 PPO zip instead of a fresh policy, or "
            "from a jax run folder (each seed from its seed_<k>/best_model.zip); default "
            "config agents/configs/ppo_finetune.yaml"
        },
    )
    resume: Path | None = dataclasses.field(
        default=None,
        metadata={
            "help": "checkpoint .zip to continue from (SAC: its replay buffer is loaded if saved "
            "beside it)"
        },
    )
    eval_freq: int = dataclasses.field(
        default=50_000, metadata={"help": "evaluate every this many env steps (0: only at the end)"}
    )
    eval_episodes: int = dataclasses.field(
        default=10, metadata={"help": "deterministic episodes per evaluation"}
    )
    eval_seed: int = dataclasses.field(
        default=1_000_000,
        metadata={
            "help": "episode j of every evaluation starts from reset(seed=eval_seed + j); "
            "independent of --seed so that runs with different seeds are compared on "
            "the same starts"
        },
    )
    checkpoint_freq: int = dataclasses.field(
        default=500_000, metadata={"help": "save a checkpoint every this many env steps (0: none)"}
    )
    progress_bar: bool = dataclasses.field(
        default=True, metadata={"help": "show a progress bar (tqdm + rich)"}
    )
    verbose: int = dataclasses.field(
        default=1, metadata={"help": "SB3 verbosity: 0 quiet, 1 training tables"}
    )


class UsageError(Exception):
    """Bad command-line input; reported in one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def parse_args(argv: list[str] | None = None) -> Args:
    """Build the parser from :class:`Args` (flag ``--x-y`` for field ``x_y``) and parse."""
    parser = _Parser(prog="train.py", description=DESCRIPTION)
    hints = typing.get_type_hints(Args)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        base = next((t for t in typing.get_args(kind) if t is not type(None)), kind)
        kw: dict[str, Any] = {"help": f.metadata["help"]}
        if f.default is dataclasses.MISSING:
            kw["required"] = True
        else:
            kw["default"] = f.default
            if f.default is not None and "default" not in kw["help"]:
                kw["help"] += f" (default: {f.default})"
        if base is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif "nargs" in f.metadata:
            kw.update(
                type=typing.get_args(base)[0],
                nargs=f.metadata["nargs"],
                metavar=f.name.upper().rstrip("S"),
            )
        else:
            kw["type"] = base
            kw["metavar"] = f.name.upper()
        if "choices" in f.metadata:
            kw["choices"] = f.metadata["choices"]
            kw.pop("metavar", None)
        parser.add_argument(flag, **kw)
    return Args(**vars(parser.parse_args(argv)))


def _check_args(args: Args) -> None:
    from f1_env.track import builtin as tracks

    if not tracks.is_known(args.track):
        raise UsageError(f"unknown track {args.track!r}; known: {tracks.known_text()}")
    if args.backend == "jax":
        if args.init is not None and args.algo != "ppo":
            raise UsageError(
                f"--init is for --algo ppo; the jax {args.algo.upper()} starts from a fresh policy"
            )
        if args.warm_start != "none":
            raise UsageError(
                "--warm-start is for --backend sb3; the jax backend starts from a fresh "
                "policy or from a trained one (--init PATH)"
            )
        if args.init is not None and not args.init.exists():
            raise UsageError(f"--init {args.init}: no such file or folder")
        if args.resume is not None and args.resume.suffix != ".npz":
            raise UsageError(
                f"--resume {args.resume}: --backend jax resumes from the "
                f"checkpoint.npz of a jax run (a .zip is an SB3 checkpoint: "
                f"use --backend sb3)"
            )
        if args.seeds is not None and len(set(args.seeds)) != len(args.seeds):
            raise UsageError(f"--seeds {' '.join(map(str, args.seeds))}: repeated seed")
    else:
        if args.seeds is not None:
            raise UsageError("--seeds is for --backend jax; --backend sb3 takes one --seed")
        if args.init is not None:
            raise UsageError("--init is for --backend jax (--backend sb3: --warm-start qss)")
        if args.resume is not None and args.resume.suffix == ".npz":
            raise UsageError(f"--resume {args.resume}: a jax-backend checkpoint; use --backend jax")
    if args.warm_start != "none" and args.resume is not None:
        raise UsageError(
            "--warm-start and --resume exclude each other (a checkpoint is already trained)"
        )
    for name, low in (
        ("timesteps", 0 if args.warm_start != "none" else 1),
        ("n_envs", 1),
        ("eval_freq", 0),
        ("eval_episodes", 1),
        ("checkpoint_freq", 0),
        ("dagger_rounds", 1),
        ("dagger_episodes", 1),
    ):
        value = getattr(args, name)
        if value is not None and value < low:
            raise UsageError(f"--{name.replace('_', '-')} must be >= {low}, got {value}")
    if args.resume is not None and not args.resume.is_file():
        raise UsageError(f"resume checkpoint not found: {args.resume}")


def _check_writable(out: Path) -> None:
    """``out`` is, or can be created as, a writable directory (checked without writing)."""
    if out.exists():
        if not out.is_dir():
            raise UsageError(f"--out {out} exists and is not a directory")
        probe = out
    else:
        probe = out.parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            raise UsageError(f"--out {out}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: {probe} is not writable")


def _versions() -> dict[str, str]:
    import gymnasium
    import jax
    import numpy
    import stable_baselines3
    import torch

    import f1_env

    return {
        "python": platform.python_version(),
        "f1lap": f1_env.__version__,
        "numpy": numpy.__version__,
        "jax": jax.__version__,
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "platform": platform.platform(),
    }


def _load_checkpoint(cls, path: Path, venv, tb_dir: Path, verbose: int):
    try:
        return cls.load(path, env=venv, device="cpu", tensorboard_log=str(tb_dir), verbose=verbose)
    except Exception as exc:  # SB3 raises many types for a corrupt or foreign file
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UsageError(
            f"cannot resume from {path}: not a {cls.__name__} checkpoint for this env ({first})"
        ) from None


def _previous_best(out: Path):
    """Best evaluation recorded by an earlier run in ``out`` (to keep best_model.zip honest)."""
    import json

    from agents.sb3.training import LapEvaluation

    try:
        best = json.loads((out / "run.json").read_text()).get("best_evaluation")
        return LapEvaluation(**best) if best else None
    except (OSError, ValueError, TypeError):
        return None


def _warm_start_qss(model, args: Args) -> dict[str, Any]:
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


def _main_jax(args: Args) -> int:
    from agents.jaxrl import run as jax_run

    seeds = args.seeds or [args.seed]
    tag = f"seed{seeds[0]}" if len(seeds) == 1 else "seeds" + "-".join(map(str, seeds))
    out = args.out or ROOT / "runs" / f"{args.algo}_jax_{args.track}_{tag}"
    _check_writable(out)
    try:
        jax_run.run(
            track_name=args.track,
            config_path=args.config,
            out=out,
            seeds=seeds,
            timesteps=args.timesteps,
            eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes,
            eval_seed=args.eval_seed,
            checkpoint_freq=args.checkpoint_freq,
            resume=args.resume,
            args_record={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            versions=_versions(),
            verbose=args.verbose,
            num_envs=args.n_envs,
            init=args.init,
            algo=args.algo,
        )
    except jax_run.RunError as exc:
        raise UsageError(str(exc)) from None
    print(f"done: {out}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Exit status: 0 done, 2 bad input (:class:`UsageError` from :func:`console_main`), 130
    interrupted (SIGINT), 143 terminated (SIGTERM); an SB3 run stopped while it learns saves a
    checkpoint first, a JAX run its seeds' models and checkpoint."""
    try:
        with interrupts.signals_raised():
            return _main(argv)
    except KeyboardInterrupt:
        print("train.py: interrupted", file=sys.stderr)
        return 130
    except interrupts.Terminated:
        print("train.py: terminated", file=sys.stderr)
        return 143


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    if args.config is None and args.backend == "jax":
        from agents.jaxrl.run import DEFAULT_CONFIGS

        name = DEFAULT_CONFIGS[args.algo]
        if args.init is not None:
            name = "configs/ppo_finetune.yaml"
        args.config = ROOT / "agents" / name
    if args.config is None:
        name = (
            "configs/sb3_dagger_finetune.yaml" if args.warm_start == "qss" else "configs/sb3.yaml"
        )
        args.config = ROOT / "agents" / name
    _check_args(args)
    if args.backend == "jax":
        return _main_jax(args)
    out = args.out or ROOT / "runs" / f"{args.algo}_{args.track}_seed{args.seed}"
    _check_writable(out)

    import numpy as np
    import torch

    torch.set_num_threads(1)
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    from agents.sb3 import training
    from f1_env.envs.gym_env import F1LapEnv
    from f1_env.envs.sb3 import F1LapSB3VecEnv

    try:
        cfg = training.load_hyperparams(args.config, args.algo)
    except training.ConfigError as exc:
        raise UsageError(str(exc)) from None
    n_envs = args.n_envs or cfg.n_envs
    total = cfg.n_timesteps if args.timesteps is None else args.timesteps
    run_name = f"{args.algo}_{args.track}_seed{args.seed}"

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
        eval_env = F1LapEnv(args.track, **{**cfg.env_kwargs, "randomize_start": True})
    except (TypeError, ValueError) as exc:
        raise UsageError(f"{args.config}: bad env_kwargs ({exc})") from None
    train_env = training.ScaleReward(venv, cfg.reward_scale)
    cls = training.ALGOS[args.algo]
    tb_dir = out / "tb"
    if args.resume is not None:
        model = _load_checkpoint(cls, args.resume, train_env, tb_dir, args.verbose)
        model.set_random_seed(model_seed)
        if model.num_timesteps >= total:
            raise UsageError(
                f"{args.resume} already has {model.num_timesteps} steps; "
                f"--timesteps {total} leaves nothing to train"
            )
        if isinstance(model, OffPolicyAlgorithm):
            buffer = training.replay_buffer_path(args.resume)
            if buffer.is_file():
                try:
                    model.load_replay_buffer(buffer)
                except Exception as exc:
                    raise UsageError(f"cannot load replay buffer {buffer} ({exc})") from None
                if model.replay_buffer.n_envs != n_envs:
                    raise UsageError(
                        f"replay buffer {buffer} was filled by "
                        f"{model.replay_buffer.n_envs} envs; use --n-envs "
                        f"{model.replay_buffer.n_envs}"
                    )
            else:  # an empty buffer: warm it up again before training
                model.learning_starts = model.num_timesteps + model.learning_starts
    else:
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
            raise UsageError(f"{args.config}: bad {args.algo} hyperparameters ({exc})") from None
        if cfg.initial_action is not None:
            training.set_initial_action(model, cfg.initial_action)
    warm_start = None
    if args.warm_start == "qss":
        warm_start = _warm_start_qss(model, args)

    # --- Everything checked: from here on the run writes into --out ------------------------
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create ({exc.strerror})") from None
    best = _previous_best(out) if args.resume is not None else None
    started = time.time()
    record: dict[str, Any] = {
        "run_name": run_name,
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
        "qss_lap_time_s": float(eval_env.env_params.ref_lap_time_s),
        "resumed_from": None if args.resume is None else str(args.resume),
        "initial_timesteps": int(model.num_timesteps),
        "versions": _versions(),
        "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "warm_start": warm_start,
        "wall_time_s": 0.0,
        "timesteps": int(model.num_timesteps),
        "last_evaluation": None,
        "best_evaluation": None if best is None else dataclasses.asdict(best),
    }

    def write_record(status: str | None = None) -> None:
        if status is not None:
            record["status"] = status
        record["wall_time_s"] = round(time.time() - started, 1)
        record["timesteps"] = int(model.num_timesteps)
        record["steps_per_s"] = round(
            (model.num_timesteps - record["initial_timesteps"]) / max(record["wall_time_s"], 1e-9),
            1,
        )
        training.write_json(record, out / "run.json")

    def on_eval(ev, is_best: bool) -> None:
        record["last_evaluation"] = dataclasses.asdict(ev)
        if is_best:
            record["best_evaluation"] = dataclasses.asdict(ev)
        write_record()

    evaluator = training.LapEvalCallback(
        eval_env,
        args.eval_freq or sys.maxsize,
        args.eval_episodes,
        eval_env_seed,
        out / "best_model.zip",
        on_eval=on_eval,
        best=best,
        verbose=args.verbose,
        at_start=warm_start is not None,
    )
    callbacks = [training.RaiseIfSignalled(), training.LapStatsCallback(), evaluator]
    if cfg.critic_warmup_steps and args.resume is None:
        callbacks.append(training.CriticWarmup(cfg.critic_warmup_steps, verbose=args.verbose))
    if args.checkpoint_freq:
        checkpoints = training.PeriodicCheckpoint(
            args.checkpoint_freq, out / "checkpoints", run_name, verbose=args.verbose
        )
        callbacks.append(checkpoints)
    write_record()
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
        write_record(word)
        return 130 if word == "interrupted" else 143
    if evaluator.last is None or evaluator.last.timesteps != model.num_timesteps:
        evaluator.evaluate()
    training.save_model(model, out / "final_model.zip")
    write_record("finished")
    print(
        f"done in {record['wall_time_s']:.0f} s ({record['steps_per_s']:.0f} steps/s): "
        f"{out / 'final_model.zip'}",
        flush=True,
    )
    venv.close()
    eval_env.close()
    return 0


def console_main() -> None:
    """``train.py`` and the ``f1lap-train`` console script: bad input exits 2 with one line."""
    from f1_env.util import jax_cache

    jax_cache.enable()
    try:
        sys.exit(main())
    except UsageError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        sys.exit(2)
