"""``train.py --backend jax``: a PPO run of :mod:`agents.jaxrl.ppo` or a SAC run of
:mod:`agents.jaxrl.sac`, with its records.

One program trains every seed of ``--seeds`` side by side. Every ``--eval-freq`` env steps
each seed's deterministic policy is evaluated in JAX from the same randomized starts
(completion rate, mean lap time), logged to TensorBoard and to ``curve.csv``, and the best so
far (completion rate, then lap time) is exported as a standard SB3 ``PPO`` (or ``SAC``) zip.
The run folder (one sub-folder ``seed_<k>/`` per seed when there are several)::

    best_model.zip  final_model.zip   SB3 models (observation normalisation folded in;
                                      with driver: qss, command policies of the QSS driver,
                                      marked so that agents.drivers drives with them)
    checkpoint.npz                    the whole training state (for --resume; SAC's replay
                                      buffers included)
    curve.csv  learning_curve.png     evaluations against env steps and wall time
    tb/                               TensorBoard scalars
    run.json                          arguments, hyperparameters, versions, evaluations
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from pathlib import Path

import numpy as np

from agents import configs, interrupts
from agents.drivers import DriverLoadError, interface_of, read_env_record
from agents.jaxrl import distributed
from agents.jaxrl.budget import Budget, BudgetError, updates_for, updates_within
from agents.jaxrl.checkpoints import BACKEND, CheckpointError, load_checkpoint, restore
from agents.jaxrl.loop import Training
from agents.jaxrl.records import RunLog, SeedRecord

ENV_ID = "F1Lap-v0"
ALGOS = ("ppo", "sac")
DEFAULT_CONFIGS = {"ppo": "configs/ppo.yaml", "sac": "configs/sac_seed_sector.yaml"}


def algo_module(algo: str):
    """The training module of ``algo``: :mod:`agents.jaxrl.ppo` or :mod:`agents.jaxrl.sac`."""
    if algo == "ppo":
        from agents.jaxrl import ppo as ppo_jax

        return ppo_jax
    if algo == "sac":
        from agents.jaxrl import sac as sac_jax

        return sac_jax
    raise RunError(f"the jax backend trains {' or '.join(ALGOS)}, not {algo!r}")


def config_class(algo: str):
    return algo_module(algo).SACConfig if algo == "sac" else algo_module(algo).PPOConfig


class RunError(ValueError):
    """Bad configuration or input for a JAX run (reported in one line, exit code 2)."""


def load_config(path: Path, algo: str = "ppo", env_id: str = ENV_ID):
    """``(config, env_kwargs, n_timesteps)`` of the entry ``algo`` -> ``env_id``
    (:func:`agents.configs.load_jax`)."""
    try:
        return configs.load_jax(path, config_class(algo), algo, env_id)
    except configs.ConfigError as exc:
        raise RunError(str(exc)) from None


def make_train_params(env_kwargs: dict, track, num_envs: int):
    """The training envs' params: ``track``'s, or with ``train_tracks`` a set of procedural
    circuits stacked one per env (env i on circuit i mod N;
    :func:`f1_env.envs.core.make_params_set`)."""
    from f1_env.envs import core
    from f1_env.track.procedural import random_track

    kwargs = dict(env_kwargs)
    spec = kwargs.pop("train_tracks", None)
    if spec is None:
        return core.make_params(track, **kwargs)
    count = min(spec["random"], num_envs)  # circuits beyond num_envs would go unused
    circuits = [
        random_track(
            spec["first_seed"] + i, n_points=spec["n_points"], widths=spec.get("widths", "uniform")
        )
        for i in range(count)
    ]
    params = core.make_params_set(circuits, **kwargs)
    import jax
    import jax.numpy as jnp

    pick = jnp.arange(num_envs) % count
    return jax.tree_util.tree_map(lambda x: x[pick], params)


MAX_SEED = 2**31 - 1  # jax.random.PRNGKey's seeds without 64-bit integers


def _check_seeds(seeds: list[int]) -> None:
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SEED:
            raise RunError(f"seed {s!r} (--seeds, --seed): must be an integer in [0, {MAX_SEED}]")


def _resumed(resume: Path, algo: str, seeds: list[int]):
    """``(meta, leaves, cfg)`` of the checkpoint ``resume``, checked against the run."""
    try:
        meta, leaves = load_checkpoint(resume)
    except CheckpointError as exc:
        raise RunError(str(exc)) from None
    if meta.get("algo", "ppo") != algo:
        raise RunError(
            f"{resume} is a checkpoint of a jax {meta.get('algo', 'ppo')} run, not {algo}"
        )
    if meta["seeds"] != list(seeds):
        raise RunError(f"{resume} was trained with --seeds {' '.join(map(str, meta['seeds']))}")
    return meta, leaves, load_config_from_meta(meta, algo)


def _initial(init: Path, algo: str, resume, seeds, cfg, config_path):
    """``(initial, init_paths, cfg)`` of ``--init``: the seeds' starting networks and the
    config with their layout."""
    if algo != "ppo":
        raise RunError(
            f"--init is for the jax PPO; the jax {algo.upper()} starts from a fresh policy"
        )
    if resume is not None:
        raise RunError("--init and --resume exclude each other (a checkpoint is already trained)")
    initial, init_paths, layout = load_initial(init, seeds)
    if cfg.normalize_obs:
        raise RunError(
            f"{config_path}: normalize_obs must be false with --init (the "
            f"initial policy acts on raw observations)"
        )
    return initial, init_paths, dataclasses.replace(cfg, **layout)


def _budget(cfg, timesteps: int | None, n_timesteps: int, start_update: int, resume) -> Budget:
    """The run's updates: exactly ``--timesteps`` (refused unless whole updates), or as many
    whole updates as fit in the config's ``n_timesteps``."""
    try:
        if timesteps is None:
            total = updates_within(n_timesteps, cfg, "the config's n_timesteps")
        else:
            total = updates_for(timesteps, cfg)
    except BudgetError as exc:
        raise RunError(str(exc)) from None
    if start_update >= total:
        raise RunError(
            f"{resume} already has {start_update * cfg.env_steps_per_update} steps; "
            f"--timesteps {total * cfg.env_steps_per_update} leaves nothing to train"
        )
    return Budget(total, cfg.env_steps_per_update, cfg.updates_per_call, start_update)


def _origin(cfg, env_kwargs: dict, init_paths) -> str:
    """Where the policy started, for the curves' titles."""
    if init_paths is None:
        origin = "from a fresh policy"
    else:
        origin = "from " + (init_paths[0].name if len(set(init_paths)) == 1 else "trained policies")
    if cfg.interface == "qss_commands":
        origin = "commanding the QSS driver, " + origin.replace("fresh", "fresh command")
    if "train_tracks" in env_kwargs:
        origin += f", trained on {env_kwargs['train_tracks']['random']} procedural circuits,"
        origin += " evaluated"
    return origin


def _run_log(algo, track_name, track, seeds, records, out, cfg, env_kwargs, budget,
             eval_params, init_paths, resume, meta, given: dict,
             writes: bool = True) -> RunLog:  # fmt: skip
    """The run's :class:`RunLog`: the record every ``run.json`` starts from (``given``: the
    arguments, the config's path, the versions), the seeds' records and TensorBoard."""
    import jax

    qss_driver_lap = qss_driver_lap_time(track, eval_params)
    record = dict(
        backend=BACKEND, algo=algo, env_id=ENV_ID, track=track_name, seeds=list(seeds),
        args=given["args"], out=str(out), total_timesteps=budget.total_timesteps,
        config=given["config"], hyperparams=dataclasses.asdict(cfg), env_kwargs=env_kwargs,
        qss_lap_time_s=float(eval_params.ref_lap_time_s), qss_driver_lap_time_s=qss_driver_lap,
        versions=given["versions"], devices=[str(d) for d in jax.devices()],
        processes=jax.process_count(),
        started=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        resumed_from=None if resume is None else str(resume),
        initial_policy=None if init_paths is None else [str(p) for p in init_paths],
        status="running",
    )  # fmt: skip
    title = f"{algo.upper()} (JAX) {_origin(cfg, env_kwargs, init_paths)} on {track_name}"
    wall_offset = 0.0 if meta is None else float(meta.get("wall_time_s", 0.0))
    return RunLog(record, records, out, title=title, qss_driver_lap_s=qss_driver_lap,
                  wall_offset_s=wall_offset, writes=writes)  # fmt: skip


def _carry_best_models(resume: Path, records: list[SeedRecord]) -> None:
    """A resumed seed's best so far is the ``best_model.zip`` beside the checkpoint: copied
    into a new ``--out``; without one to copy the record forgets that best, so that the next
    evaluation exports the best model its record names."""
    import shutil

    from f1_env.util.atomic import replacing

    for rec in records:
        here = rec.folder / "best_model.zip"
        if rec.best is None or here.exists():
            continue
        old = resume.parent if len(records) == 1 else resume.parent / f"seed_{rec.seed}"
        if (old / "best_model.zip").is_file():
            with replacing(here, ".zip") as tmp:
                shutil.copyfile(old / "best_model.zip", tmp)
        else:
            rec.best = None


def _config(config_path: Path, algo: str, num_envs: int | None):
    """``(config, env_kwargs, n_timesteps)`` of the run: the file's, ``--n-envs`` on top."""
    cfg, env_kwargs, n_timesteps = load_config(config_path, algo)
    if num_envs is not None:
        cfg = dataclasses.replace(cfg, num_envs=num_envs)
        try:
            cfg.check()
        except ValueError as exc:
            raise RunError(f"--n-envs {num_envs}: {exc}") from None
    return cfg, env_kwargs, n_timesteps


def _seed_records(seeds: list[int], out: Path, meta: dict | None):
    """Each seed's folder (``out``, or ``out/seed_<k>`` for several) and record, a resumed
    run's evaluations and best carried on."""
    folders = [out] if len(seeds) == 1 else [out / f"seed_{s}" for s in seeds]
    records = [SeedRecord(s, f) for s, f in zip(seeds, folders)]
    for rec, prev in zip(records, (meta or {}).get("records", [])):
        rec.evaluations, rec.best = prev["evaluations"], prev["best"]
    return folders, records


def _check_processes(algo: str, cfg) -> bool:
    """A run of several processes: PPO, its env batch divisible by the devices. Returns
    whether this process writes the run (:func:`agents.jaxrl.distributed.writer`)."""
    import jax

    if jax.process_count() == 1:
        return True
    if algo != "ppo":
        raise RunError(
            f"the jax {algo.upper()} runs in one process (its replay buffer is sampled as a "
            "whole); several processes train --algo ppo"
        )
    if cfg.num_envs % jax.device_count():
        raise RunError(
            f"num_envs {cfg.num_envs} does not divide over the {jax.device_count()} devices of "
            f"the {jax.process_count()} processes"
        )
    return distributed.writer()


def _make_folders(folders: list[Path], out: Path) -> None:
    try:
        for folder in folders:
            folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"--out {out}: cannot create {folder} ({exc.strerror})") from None


def run(
    *,
    track_name: str,
    config_path: Path,
    out: Path,
    seeds: list[int],
    timesteps: int | None,
    eval_freq: int,
    eval_episodes: int,
    eval_seed: int,
    checkpoint_freq: int,
    resume: Path | None,
    args_record: dict,
    versions: dict,
    verbose: int = 1,
    num_envs: int | None = None,
    init: Path | None = None,
    algo: str = "ppo",
) -> dict:
    """Train, evaluate and record; returns the run record. Raises :class:`RunError` on bad
    input before anything is written. Training runs to exactly the budget (``--timesteps``,
    whole updates; the last chunk cut to fit) with the learning rate's schedule ending there.
    A SIGINT or SIGTERM is taken between chunks (:mod:`agents.jaxrl.loop`): the seeds'
    models, the checkpoint and the record ("interrupted" or "terminated") are written, then
    KeyboardInterrupt or :class:`agents.interrupts.Terminated` is raised again."""
    _check_seeds(seeds)
    learner = algo_module(algo)
    cfg, env_kwargs, n_timesteps = _config(config_path, algo, num_envs)
    meta = leaves = initial = init_paths = None
    if resume is not None:
        meta, leaves, cfg = _resumed(resume, algo, seeds)
    if init is not None:
        initial, init_paths, cfg = _initial(init, algo, resume, seeds, cfg, config_path)
    start_update = 0 if meta is None else int(meta["updates"])
    budget = _budget(cfg, timesteps, n_timesteps, start_update, resume)
    import jax

    from f1_env.envs import core
    from f1_env.track import builtin as tracks

    writes = _check_processes(algo, cfg)
    verbose = verbose if writes else 0
    track = tracks.get(track_name)
    try:
        env_params = make_train_params(env_kwargs, track, cfg.num_envs)
    except (TypeError, ValueError) as exc:
        raise RunError(f"{config_path}: bad env_kwargs ({exc})") from None
    eval_params = core.make_params(track, randomize_start=True)
    folders, records = _seed_records(seeds, out, meta)
    with interrupts.deferred():  # from here on a signal stops the run between chunks
        if writes:  # everything checked: the run writes into --out
            _make_folders(folders, out)
        if resume is not None and writes:
            _carry_best_models(Path(resume), records)
        from f1_env.envs.gym_env import F1LapEnv

        total = budget.total_updates
        state = learner.make_init(cfg, env_params, total, initial)(
            jax.vmap(jax.random.PRNGKey)(np.asarray(seeds))
        )
        if meta is not None:
            try:
                state = restore(state, leaves)
            except CheckpointError as exc:
                raise RunError(f"{resume}: {exc}") from None
        state = jax.block_until_ready(learner.shard_envs(state))
        log = _run_log(
            algo, track_name, track, seeds, records, out, cfg, env_kwargs, budget, eval_params,
            init_paths, resume, meta,
            dict(args=args_record, config=str(config_path), versions=versions), writes,
        )  # fmt: skip
        training = Training(
            learner=learner, cfg=cfg, algo=algo, budget=budget, log=log, out=out,
            make_chunk=lambda n: learner.make_train_chunk(
                dataclasses.replace(cfg, updates_per_call=n), env_params, total, len(seeds)
            ),
            evaluate=learner.make_evaluate(cfg, eval_params, eval_episodes, eval_seed),
            spaces_env=F1LapEnv(track_name, step_backend="xla"),  # never steps
            driven=driven_env(cfg, track_name),
            eval_freq=eval_freq, checkpoint_freq=checkpoint_freq, verbose=verbose,
        )  # fmt: skip
        if verbose:
            print(
                f"jax {algo.upper()} on {track_name}: seeds {seeds}, {cfg.num_envs} envs, "
                f"{cfg.env_steps_per_update} env steps per update, "
                f"{budget.total_timesteps} env steps per seed -> {out}",
                flush=True,
            )
        return training.train(state)


def load_initial(path: Path, seeds: list[int]):
    """The initial networks of ``--init``: an SB3 PPO zip for every seed, or a JAX run
    folder whose ``seed_<k>/best_model.zip`` (or ``best_model.zip`` for one seed) starts seed
    ``k``. Returns ``(initial, paths, layout)`` for :func:`agents.jaxrl.ppo.make_init`."""
    from stable_baselines3 import PPO

    from agents.jaxrl import ppo as ppo_jax

    path = Path(path)
    if path.is_dir():
        per_seed = [path / f"seed_{s}" / "best_model.zip" for s in seeds]
        paths = (
            per_seed
            if all(p.is_file() for p in per_seed)
            else [path / "best_model.zip"] * len(seeds)
        )
    else:
        paths = [path] * len(seeds)
    initial, layouts = [], []
    for p in paths:
        if not p.is_file():
            raise RunError(f"--init {path}: no SB3 PPO model at {p}")
        try:
            model = PPO.load(p, device="cpu")
        except Exception as exc:  # noqa: BLE001 - any failure to read is the same bad input
            raise RunError(f"--init {p}: not an SB3 PPO model ({type(exc).__name__})") from None
        try:
            net, stats, layout = ppo_jax.from_sb3(model)
        except ValueError as exc:
            raise RunError(f"--init {p}: {exc}") from None
        try:  # the env the model drives: its interface and decision period
            driven = read_env_record(model, p)
        except DriverLoadError as exc:
            raise RunError(f"--init {exc}") from None
        layout["interface"], layout["action_repeat"] = interface_of(driven)
        initial.append((net, stats))
        layouts.append(layout)
    if any(lay != layouts[0] for lay in layouts):
        raise RunError(f"--init {path}: the seeds' models have different layouts")
    return initial, paths, layouts[0]


def qss_driver_lap_time(track, eval_params) -> float:
    """The QSS driver's lap from the standard start (the benchmark the curves are drawn
    against), one :func:`f1_env.envs.rollout.rollout`."""
    import jax

    from f1_env.envs import core, rollout
    from f1_env.envs.qss_driver import QSSDriver

    params = dataclasses.replace(eval_params, randomize_start=False)
    driver = QSSDriver(track, params.vehicle)
    _, final, _ = rollout.rollout(
        rollout.parameterless(driver.jax_policy),
        None,
        jax.random.PRNGKey(0),
        params,
        rollout.max_steps(params),
    )
    return float(final.time_s) if int(final.reason) == core.LAP_COMPLETED else math.nan


def load_config_from_meta(meta: dict, algo: str = "ppo"):
    return configs.from_record(config_class(algo), meta["hyperparams"])


def driven_env(cfg, track_name: str) -> dict:
    """The env an exported model drives (:func:`agents.drivers.env_record`): its interface's
    id on the training track, ``action_repeat`` when it is not the interface's default."""
    from f1_env.envs import interfaces

    spec = interfaces.get(cfg.interface)
    kwargs = {"track": track_name}
    if cfg.action_repeat != spec.action_repeat:
        kwargs["action_repeat"] = cfg.action_repeat
    return {"env_id": spec.env_id, "env_kwargs": kwargs}
