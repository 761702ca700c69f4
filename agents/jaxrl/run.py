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

import csv
import dataclasses
import datetime
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents import interrupts
from agents.drivers import DriverLoadError, interface_of, read_env_record, save_with_env
from agents.sb3.training import write_json as write_json_atomic
from f1_env.util.atomic import replacing

ENV_ID = "F1Lap-v0"
BACKEND = "jax"
RUN_KEYS = ("n_timesteps", "env_kwargs", "train_tracks")
TRAIN_TRACK_KEYS = {
    "random": "number of procedural circuits (f1_env.track.builtin.random_track)",
    "first_seed": "seed of the first of them",
    "n_points": "grid points of each (one size for all)",
    "widths": "uniform (one half width a lap) or varying (per side, along the lap)",
}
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
    """``(config, env_kwargs, n_timesteps)`` from the YAML entry ``algo`` -> ``env_id``
    (a :class:`agents.jaxrl.ppo.PPOConfig` or :class:`agents.jaxrl.sac.SACConfig`)."""
    config_cls = config_class(algo)

    entry = _entry(Path(path), algo, env_id)
    fields = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(entry) - fields - set(RUN_KEYS))
    if unknown:
        raise RunError(
            f"{path}: unknown key(s) {', '.join(unknown)} for the jax backend's "
            f"{algo} (known: {', '.join(sorted(fields | set(RUN_KEYS)))})"
        )
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in entry.items() if k in fields}
    try:
        cfg = config_cls(**kw)
        cfg.check()
    except (TypeError, ValueError) as exc:
        raise RunError(f"{path}: {exc}") from None
    n_timesteps = entry.get("n_timesteps", 10_000_000)
    env_kwargs = dict(entry.get("env_kwargs") or {})
    if "train_tracks" in entry:
        env_kwargs["train_tracks"] = _train_tracks(entry["train_tracks"], path)
    return cfg, env_kwargs, int(n_timesteps)


def _entry(path: Path, algo: str, env_id: str, seen: tuple = ()) -> dict:
    """The YAML entry ``algo`` -> ``env_id`` of ``path``; an entry with ``base: FILE`` (a
    file beside it) is that file's entry with this one's keys on top."""
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise RunError(f"cannot read hyperparameter file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise RunError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    entry = (doc or {}).get(algo, {}).get(env_id) if isinstance(doc, dict) else None
    if not isinstance(entry, dict):
        raise RunError(f"{path}: no '{algo}: {env_id}:' entry")
    entry = dict(entry)
    base = entry.pop("base", None)
    if base is None:
        return entry
    if not isinstance(base, str) or path.name in seen:
        raise RunError(f"{path}: base = {base!r}: a YAML file beside it, without cycles")
    return {**_entry(path.parent / base, algo, env_id, (*seen, path.name)), **entry}


def _train_tracks(spec, path) -> dict:
    """The ``train_tracks:`` entry: train on procedural circuits instead of ``--track``."""
    if not isinstance(spec, dict) or "random" not in spec:
        raise RunError(
            f"{path}: train_tracks needs 'random: N' (and optionally first_seed, n_points, widths)"
        )
    unknown = sorted(set(spec) - set(TRAIN_TRACK_KEYS))
    if unknown:
        raise RunError(
            f"{path}: unknown key(s) {', '.join(unknown)} in train_tracks (known: "
            f"{', '.join(TRAIN_TRACK_KEYS)})"
        )
    out = dict(
        random=spec["random"],
        first_seed=spec.get("first_seed", 1_000_000),
        n_points=spec.get("n_points", 7001),
        widths=spec.get("widths", "uniform"),
    )
    from f1_env.track.procedural import WIDTH_STYLES

    if out["widths"] not in WIDTH_STYLES:
        raise RunError(
            f"{path}: train_tracks widths = {out['widths']!r}: one of {', '.join(WIDTH_STYLES)}"
        )
    for key, low in (("random", 1), ("first_seed", 0), ("n_points", 1000)):
        v = out[key]
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
            raise RunError(f"{path}: train_tracks {key} = {v!r}: must be an integer >= {low}")
    return out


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


@dataclasses.dataclass
class SeedRecord:
    """What one seed's folder records."""

    seed: int
    folder: Path
    evaluations: list = dataclasses.field(default_factory=list)
    best: dict | None = None


def _evaluation(timesteps, wall_s, completed, lap_s, progress) -> dict:
    completed = np.asarray(completed, bool)
    laps = np.asarray(lap_s, float)[completed]
    return dict(
        timesteps=int(timesteps),
        wall_time_s=round(float(wall_s), 1),
        episodes=int(completed.size),
        completion_rate=float(completed.mean()),
        mean_progress=float(np.mean(progress)),
        mean_lap_time_s=float(laps.mean()) if laps.size else None,
        best_lap_time_s=float(laps.min()) if laps.size else None,
    )


def _score(ev: dict) -> tuple[float, float]:
    lap = ev["mean_lap_time_s"]
    return (ev["completion_rate"], -lap if lap is not None else -math.inf)


def save_checkpoint(path: Path, state, meta: dict) -> None:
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
        raise RunError(
            f"cannot resume from {path}: not a jax-backend checkpoint ({type(exc).__name__})"
        ) from None
    if meta.get("backend") != BACKEND:
        raise RunError(f"cannot resume from {path}: not a jax-backend checkpoint")
    return meta, leaves


def plot_curves(records: list[SeedRecord], qss_driver_lap_s: float, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharey="row")
    for rec in records:
        evs = rec.evaluations
        if not evs:
            continue
        steps = np.array([e["timesteps"] for e in evs]) / 1e6
        wall = np.array([e["wall_time_s"] for e in evs]) / 60.0
        comp = np.array([e["completion_rate"] for e in evs]) * 100
        prog = np.array([e.get("mean_progress", np.nan) for e in evs]) * 100
        lap = np.array(
            [np.nan if e["mean_lap_time_s"] is None else e["mean_lap_time_s"] for e in evs]
        )
        for col, x in enumerate((steps, wall)):
            (line,) = axes[0, col].plot(x, comp, label=f"seed {rec.seed}: laps completed")
            axes[0, col].plot(
                x, prog, ls=":", color=line.get_color(), label=f"seed {rec.seed}: distance reached"
            )
            axes[1, col].plot(x, lap, marker=".", label=f"seed {rec.seed}")
    for col, xlabel in enumerate(("env steps [millions]", "wall time [min]")):
        axes[1, col].axhline(qss_driver_lap_s, color="k", ls="--", lw=1, label="QSS driver")
        axes[1, col].axhline(
            1.03 * qss_driver_lap_s, color="0.5", ls=":", lw=1, label="QSS driver +3 %"
        )
        axes[1, col].set_xlabel(xlabel)
        axes[0, col].grid(alpha=0.3)
        axes[1, col].grid(alpha=0.3)
    axes[0, 0].set_ylabel("laps completed, distance [%]")
    axes[1, 0].set_ylabel("mean lap time [s]")
    laps = [
        e["mean_lap_time_s"]
        for r in records
        for e in r.evaluations
        if e["mean_lap_time_s"] is not None
    ]
    low = min([qss_driver_lap_s, *laps]) * 0.985
    high = min(max([qss_driver_lap_s * 1.04, *laps]) * 1.01, qss_driver_lap_s * 1.2)
    axes[1, 0].set_ylim(low, high)
    if any(rec.evaluations for rec in records):
        axes[0, 0].legend(loc="lower right", fontsize=8)
    axes[1, 1].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    with replacing(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _write_curve_csv(rec: SeedRecord) -> None:
    path = rec.folder / "curve.csv"
    with replacing(path, ".csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(
            fh,
            fieldnames=[
                "timesteps",
                "wall_time_s",
                "completion_rate",
                "mean_progress",
                "mean_lap_time_s",
                "best_lap_time_s",
                "episodes",
            ],
        )
        w.writeheader()
        for ev in rec.evaluations:
            w.writerow({k: ev.get(k) for k in w.fieldnames})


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
    input before anything is written. A KeyboardInterrupt or
    :class:`agents.interrupts.Terminated` during training is raised again once the seeds'
    models, the checkpoint and the record ("interrupted" or "terminated") are written."""
    learner = algo_module(algo)
    cfg, env_kwargs, n_timesteps = load_config(config_path, algo)
    if num_envs is not None:
        cfg = dataclasses.replace(cfg, num_envs=num_envs)
        try:
            cfg.check()
        except ValueError as exc:
            raise RunError(f"--n-envs {num_envs}: {exc}") from None
    total = n_timesteps if timesteps is None else timesteps
    meta = None
    if resume is not None:
        meta, leaves = load_checkpoint(resume)
        if meta.get("algo", "ppo") != algo:
            raise RunError(
                f"{resume} is a checkpoint of a jax {meta.get('algo', 'ppo')} run, not {algo}"
            )
        if meta["seeds"] != list(seeds):
            raise RunError(f"{resume} was trained with --seeds {' '.join(map(str, meta['seeds']))}")
        cfg = load_config_from_meta(meta, algo)
    initial, init_paths = None, None
    if init is not None:
        if algo != "ppo":
            raise RunError(
                f"--init is for the jax PPO; the jax {algo.upper()} starts from a fresh policy"
            )
        if resume is not None:
            raise RunError(
                "--init and --resume exclude each other (a checkpoint is already trained)"
            )
        initial, init_paths, layout = load_initial(init, seeds)
        if cfg.normalize_obs:
            raise RunError(
                f"{config_path}: normalize_obs must be false with --init (the "
                f"initial policy acts on raw observations)"
            )
        cfg = dataclasses.replace(cfg, **layout)
    import jax

    from f1_env.envs import core
    from f1_env.track import builtin as tracks

    track = tracks.get(track_name)
    try:
        env_params = make_train_params(env_kwargs, track, cfg.num_envs)
    except (TypeError, ValueError) as exc:
        raise RunError(f"{config_path}: bad env_kwargs ({exc})") from None
    eval_params = core.make_params(track, randomize_start=True)
    total_updates = max(1, math.ceil(total / cfg.env_steps_per_update))
    start_update = 0 if meta is None else int(meta["updates"])
    if start_update >= total_updates:
        raise RunError(
            f"{resume} already has {start_update * cfg.env_steps_per_update} steps; "
            f"--timesteps {total} leaves nothing to train"
        )
    folders = [out] if len(seeds) == 1 else [out / f"seed_{s}" for s in seeds]
    records = [SeedRecord(s, f) for s, f in zip(seeds, folders)]
    if meta is not None:
        for rec, prev in zip(records, meta.get("records", [])):
            rec.evaluations, rec.best = prev["evaluations"], prev["best"]

    # --- Everything checked: from here on the run writes into --out ---------------------
    for rec in records:
        rec.folder.mkdir(parents=True, exist_ok=True)
    from f1_env.envs.gym_env import F1LapEnv

    spaces_env = F1LapEnv(track_name)  # the observation and action spaces of the export
    init_fn = learner.make_init(cfg, env_params, total_updates, initial)
    chunk = learner.make_train_chunk(cfg, env_params, total_updates, len(seeds))
    evaluate = learner.make_evaluate(cfg, eval_params, eval_episodes, eval_seed)
    state = init_fn(jax.vmap(jax.random.PRNGKey)(np.asarray(seeds)))
    if meta is not None:
        treedef = jax.tree_util.tree_structure(state)
        state = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in leaves])
    state = jax.block_until_ready(learner.shard_envs(state))

    from torch.utils.tensorboard import SummaryWriter

    writers = [SummaryWriter(str(out / "tb" / f"seed_{s}")) for s in seeds]
    qss_lap = float(eval_params.ref_lap_time_s)
    qss_driver_lap = qss_driver_lap_time(track, eval_params)
    started = time.time()
    wall_offset = 0.0 if meta is None else float(meta.get("wall_time_s", 0.0))
    record: dict[str, Any] = dict(
        backend=BACKEND,
        algo=algo,
        env_id=ENV_ID,
        track=track_name,
        seeds=list(seeds),
        args=args_record,
        out=str(out),
        total_timesteps=int(total_updates * cfg.env_steps_per_update),
        config=str(config_path),
        hyperparams=dataclasses.asdict(cfg),
        env_kwargs=env_kwargs,
        qss_lap_time_s=qss_lap,
        qss_driver_lap_time_s=qss_driver_lap,
        versions=versions,
        devices=[str(d) for d in jax.devices()],
        started=datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        resumed_from=None if resume is None else str(resume),
        initial_policy=None if init_paths is None else [str(p) for p in init_paths],
        status="running",
    )
    if init_paths is None:
        origin = "from a fresh policy"
    else:
        origin = "from " + (init_paths[0].name if len(set(init_paths)) == 1 else "trained policies")
    if cfg.interface == "qss_commands":
        origin = "commanding the QSS driver, " + origin.replace("fresh", "fresh command")
    if "train_tracks" in env_kwargs:
        origin += f", trained on {env_kwargs['train_tracks']['random']} procedural circuits,"
        origin += " evaluated"

    def wall():
        return wall_offset + time.time() - started

    def export(rec_i: int, name: str):
        net = learner.unstack(state.net, rec_i)
        stats = learner.unstack(state.stats, rec_i)
        model = learner.to_sb3(net, stats, cfg, spaces_env)
        path = records[rec_i].folder / name
        with replacing(path, ".zip") as tmp:
            save_with_env(model, tmp, **driven_env(cfg, track_name))

    def write_records(status: str):
        record["status"] = status
        record["wall_time_s"] = round(wall(), 1)
        record["timesteps"] = int(update * cfg.env_steps_per_update)
        record["steps_per_s_per_seed"] = round(
            (update - start_update) * cfg.env_steps_per_update / max(time.time() - started, 1e-9), 1
        )
        record["env_steps_per_s"] = record["steps_per_s_per_seed"] * len(seeds)
        for rec in records:
            per_seed = dict(
                record,
                seed=rec.seed,
                seeds=[rec.seed],
                best_evaluation=rec.best,
                last_evaluation=rec.evaluations[-1] if rec.evaluations else None,
                evaluations=rec.evaluations,
            )
            write_json_atomic(per_seed, rec.folder / "run.json")
            _write_curve_csv(rec)
        if len(records) > 1:
            summary = dict(
                record,
                results=[
                    dict(
                        seed=r.seed,
                        best_evaluation=r.best,
                        last_evaluation=r.evaluations[-1] if r.evaluations else None,
                    )
                    for r in records
                ],
            )
            write_json_atomic(summary, out / "run.json")
        for rec in records:
            plot_curves(
                [rec],
                qss_driver_lap,
                rec.folder / "learning_curve.png",
                f"{algo.upper()} (JAX) {origin} on {track_name}, seed {rec.seed}",
            )
        if len(records) > 1:
            plot_curves(
                records,
                qss_driver_lap,
                out / "learning_curve.png",
                f"{algo.upper()} (JAX) {origin} on {track_name}, {len(records)} seeds",
            )

    def checkpoint():
        meta_out = dict(
            backend=BACKEND,
            algo=algo,
            seeds=list(seeds),
            updates=int(update),
            hyperparams=dataclasses.asdict(cfg),
            wall_time_s=wall(),
            records=[dict(evaluations=r.evaluations, best=r.best) for r in records],
        )
        save_checkpoint(out / "checkpoint.npz", state, meta_out)

    update = start_update
    steps_per_chunk = cfg.updates_per_call * cfg.env_steps_per_update
    next_eval = update * cfg.env_steps_per_update + max(eval_freq, 1)
    next_ckpt = update * cfg.env_steps_per_update + (checkpoint_freq or math.inf)
    if verbose:
        print(
            f"jax {algo.upper()} on {track_name}: seeds {seeds}, {cfg.num_envs} envs, "
            f"{cfg.env_steps_per_update} env steps per update, "
            f"{total_updates * cfg.env_steps_per_update} env steps per seed -> {out}",
            flush=True,
        )
    write_records("running")
    stopped = None  # the KeyboardInterrupt or Terminated that ended the loop
    try:
        while update < total_updates:
            interrupts.raise_if_signalled()
            state, metrics = chunk(state)
            update += cfg.updates_per_call
            steps = update * cfg.env_steps_per_update
            metrics = jax.device_get(metrics)
            for i, w in enumerate(writers):
                for k, v in metrics.items():
                    finite = np.asarray(v[i])[np.isfinite(v[i])]  # SAC's collect-only chunks
                    if finite.size:  # have no losses
                        w.add_scalar(f"train/{k}", float(finite.mean()), steps)
            last = update >= total_updates
            if steps >= next_eval or last:
                next_eval = steps + max(eval_freq, steps_per_chunk)
                completed, lap, progress = jax.device_get(evaluate(state.net, state.stats))
                for i, rec in enumerate(records):
                    ev = _evaluation(steps, wall(), completed[i], lap[i], progress[i])
                    rec.evaluations.append(ev)
                    writers[i].add_scalar("eval/completion_rate", ev["completion_rate"], steps)
                    if ev["mean_lap_time_s"] is not None:
                        writers[i].add_scalar("eval/mean_lap_time_s", ev["mean_lap_time_s"], steps)
                    if rec.best is None or _score(ev) > _score(rec.best):
                        rec.best = ev
                        export(i, "best_model.zip")
                    if verbose:
                        lap_txt = (
                            "-"
                            if ev["mean_lap_time_s"] is None
                            else f"{ev['mean_lap_time_s']:.3f} s"
                        )
                        print(
                            f"seed {rec.seed} @ {steps / 1e6:.1f} M steps, {wall():.0f} s: "
                            f"completed {ev['completion_rate']:.0%}, mean lap {lap_txt}, "
                            f"distance {ev['mean_progress']:.0%}",
                            flush=True,
                        )
                write_records("running")
            if steps >= next_ckpt:
                next_ckpt = steps + checkpoint_freq
                checkpoint()
    except (KeyboardInterrupt, interrupts.Terminated) as exc:
        stopped = exc
    for i in range(len(records)):
        export(i, "final_model.zip")
    checkpoint()
    if stopped is None:
        write_records("finished")
    else:
        write_records("interrupted" if isinstance(stopped, KeyboardInterrupt) else "terminated")
    for w in writers:
        w.close()
    spaces_env.close()
    if stopped is not None:
        raise stopped  # saved: the caller exits with the signal's status
    return record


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


# Run records before the action interfaces named them by their action map ("driver").
_OLD_DRIVERS = {"none": "controls", "qss": "qss_commands"}


def load_config_from_meta(meta: dict, algo: str = "ppo"):
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["hyperparams"].items()}
    if "driver" in kw:
        kw["interface"] = _OLD_DRIVERS.get(kw["driver"], kw.pop("driver"))
        kw.pop("driver", None)
    return config_class(algo)(**kw)


def driven_env(cfg, track_name: str) -> dict:
    """The env an exported model drives (:func:`agents.drivers.env_record`): its interface's
    id on the training track, ``action_repeat`` when it is not the interface's default."""
    from f1_env.envs import interfaces

    spec = interfaces.get(cfg.interface)
    kwargs = {"track": track_name}
    if cfg.action_repeat != spec.action_repeat:
        kwargs["action_repeat"] = cfg.action_repeat
    return {"env_id": spec.env_id, "env_kwargs": kwargs}
