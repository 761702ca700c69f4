"""The ``train.py`` command: typed arguments, their checks, seeds, and the SB3 and JAX runs.

The script's docstring says what a run writes; the training helpers are
:mod:`agents.sb3.training` (SB3), :mod:`agents.sb3.imitation` (DAgger) and :mod:`agents.jaxrl.run`.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import sys
from pathlib import Path

from agents import arguments, interrupts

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
    coordinator_address: str | None = dataclasses.field(
        default=None,
        metadata={
            "help": "jax backend, several processes (jax.distributed): host:port of process 0 "
            "(default: JAX_COORDINATOR_ADDRESS, or found in a SLURM job step)"
        },
    )
    num_processes: int | None = dataclasses.field(
        default=None,
        metadata={"help": "jax backend: the number of processes (default: JAX_NUM_PROCESSES)"},
    )
    process_id: int | None = dataclasses.field(
        default=None,
        metadata={"help": "jax backend: this process's index (default: JAX_PROCESS_ID)"},
    )


class UsageError(Exception):
    """Bad command-line input; reported in one line with exit code 2."""


def parse_args(argv: list[str] | None = None) -> Args:
    """:class:`Args` from the command line (:func:`agents.arguments.parse`)."""
    return arguments.parse(Args, argv, prog="train.py", description=DESCRIPTION, error=UsageError)


def check_args(args: Args) -> None:
    """A :class:`UsageError` naming the first bad argument (nothing is written)."""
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
        if args.coordinator_address or args.num_processes or args.process_id is not None:
            raise UsageError(
                "--coordinator-address, --num-processes and --process-id are for --backend jax"
            )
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


def _main_jax(args: Args) -> int:
    from agents.jaxrl import distributed
    from agents.jaxrl import run as jax_run

    if distributed.wanted(args.coordinator_address, args.num_processes):
        try:
            distributed.initialize(args.coordinator_address, args.num_processes, args.process_id)
        except distributed.DistributedError as exc:
            raise UsageError(str(exc)) from None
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
    if distributed.writer():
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


def default_config(args: Args) -> Path:
    """The hyperparameter file of a run: ``--config``, else the default of its backend and
    start (shown in ``--help``)."""
    if args.config is not None:
        return args.config
    if args.backend == "jax":
        from agents.jaxrl.run import DEFAULT_CONFIGS

        name = "configs/ppo_finetune.yaml" if args.init is not None else DEFAULT_CONFIGS[args.algo]
    else:
        name = (
            "configs/sb3_dagger_finetune.yaml" if args.warm_start == "qss" else "configs/sb3.yaml"
        )
    return ROOT / "agents" / name


def _main(argv: list[str] | None) -> int:
    args = parse_args(argv)
    args.config = default_config(args)
    check_args(args)
    if args.backend == "jax":
        return _main_jax(args)
    return _main_sb3(args)


def _main_sb3(args: Args) -> int:
    from agents import configs
    from agents.sb3 import run as sb3_run
    from agents.sb3 import training

    out = args.out or ROOT / "runs" / f"{args.algo}_{args.track}_seed{args.seed}"
    _check_writable(out)
    try:
        cfg = training.load_hyperparams(args.config, args.algo)
        return sb3_run.run(args, cfg, out, _versions())
    except (configs.ConfigError, sb3_run.RunError) as exc:
        raise UsageError(str(exc)) from None


def console_main() -> None:
    """``train.py`` and the ``f1lap-train`` console script: bad input exits 2 with one line."""
    from f1_env.util import jax_cache

    jax_cache.enable()
    try:
        sys.exit(main())
    except UsageError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    console_main()
