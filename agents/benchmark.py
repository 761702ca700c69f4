"""The F1Lap benchmark: one fixed suite of tracks and starts, one command for any driver.

``f1lap-benchmark --policy ppo`` (or ``python -m agents.benchmark``) drives each ``--policy``
(``qss``, a shipped driver's name, an SB3 PPO or SAC ``.zip``, or a ``train.py --out`` folder,
whose ``best_model.zip`` is taken) over the suite and writes ``NAME.json`` and ``NAME.md`` (a
leaderboard row) to ``--out`` (default ``results/benchmark/``).

The suite, ``F1Lap-bench-v0``:

* **tracks**: the built-in ``seed_sector``, ``gp_circuit`` and ``short_circuit``; the 20 real
  circuits of ``f1_env.tracks.circuit_names()``; four procedural circuits held out of every
  training set of the project (``random_900001`` ... ``random_900004``: the env's
  ``track="random"`` pool is ``random_0 ... random_31``, the any-track driver's circuits are
  seeds from 1 000 000);
* **starts**: three per track, ``reset(seed=k)`` for k = 0, 1, 2 with ``randomize_start=True``
  (the functional core's ``reset(PRNGKey(k))``), the default car and env options;
* **the driver's env**: the id and keyword arguments its zip records (the interface and its
  decision period), with the suite's track. The circuits run on one common grid (resampled
  to the longest circuit's size by :func:`f1_env.envs.core.make_params_set`), so that one
  compiled program drives them all; ``seed_sector`` (an open track) runs on its own.
* **metrics**, per track: laps completed, their mean lap time, the QSS driver's on the same
  starts, the gap to it (when both complete every start), and the gap to the optimal lap
  (the minimum-time lap of the same car, :func:`f1_env.ocp.min_time_lap`, shipped in
  ``agents/benchmark_optimal.json``, so that no solver runs). The summary: the completion
  rate, the tracks completed from every start, the mean gap to the QSS driver over those,
  the number of tracks where the driver is faster than the QSS driver, and the mean gap to
  the optimal lap over the tracks that have one.

``--leaderboard`` rebuilds ``docs/leaderboard.md`` and the README's results table from the
results in ``docs/leaderboard.json`` (:mod:`agents.leaderboard`). Bad input is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from agents import laps
from agents.drivers import DriverLoadError, LearnedDriver, load_driver

SUITE = "F1Lap-bench-v0"
BUILTIN = ("seed_sector", "gp_circuit", "short_circuit")
PROCEDURAL = tuple(f"random_{seed}" for seed in (900001, 900002, 900003, 900004))
STARTS = (0, 1, 2)
OPTIMAL_FILE = Path(__file__).resolve().parent / "benchmark_optimal.json"


class UsageError(ValueError):
    """Bad input: one line, exit status 2."""


def suite_tracks() -> tuple[str, ...]:
    from f1_env.track import builtin as tracks

    return (*BUILTIN, *tracks.circuit_names(), *PROCEDURAL)


def group_of(name: str) -> str:
    if name in BUILTIN:
        return "built-in"
    return "procedural" if name in PROCEDURAL else "real"


# --- Drivers ------------------------------------------------------------------------------


@dataclasses.dataclass
class Driver:
    """A driver as the benchmark runs it: a deterministic JAX policy and its interface."""

    name: str
    spec: str
    policy_apply: object
    policy_params: object
    interface: str
    action_repeat: int
    env_id: str
    env_kwargs: dict
    record: dict | None  # the JSON record beside a zip (training budget), if any


def functional(driver: LearnedDriver):
    """``(policy_apply, policy_params)``: a learned driver's deterministic policy in JAX, the
    same weights (SB3 PPO and SAC ``MlpPolicy``; :mod:`agents.jaxrl.export`)."""
    if type(driver.model).__name__ == "SAC":
        from agents.jaxrl import sac_export, sac_networks

        return sac_networks.policy_apply, sac_export.actor_from_sb3(driver.model)
    from agents.jaxrl import export, networks

    try:
        net, stats, layout = export.from_sb3(driver.model)
    except ValueError as exc:
        raise UsageError(f"{driver.path}: {exc}") from None
    return networks.policy_apply_for(layout["activation"]), networks.acting_policy(net, stats)


def resolve(spec: str) -> Driver:
    """The driver ``spec`` names: ``qss``, a shipped name, a model zip or a run folder."""
    if spec == "qss":
        q = laps.qss_commands_driver()
        return Driver(q.name, spec, q.policy_apply, q.policy_params, q.interface,
                      q.action_repeat, "F1Lap-v0", {}, None)  # fmt: skip
    path = Path(spec)
    if path.is_dir():
        found = sorted(path.glob("best_model.zip")) or sorted(path.glob("seed_*/best_model.zip"))
        if not found:
            raise UsageError(f"policy {spec!r}: no best_model.zip in that run folder")
        spec = str(found[0])
    try:
        driver = load_driver(spec, None)
    except DriverLoadError as exc:
        raise UsageError(f"policy {spec!r}: {exc}") from None
    if not isinstance(driver, LearnedDriver):
        raise UsageError(f"policy {spec!r}: not a learned driver")
    import torch

    torch.set_num_threads(1)
    apply, params = functional(driver)
    side = driver.path.with_suffix(".json")
    record = json.loads(side.read_text()) if side.is_file() else None
    return Driver(driver.name, spec, apply, params, driver.interface, driver.action_repeat,
                  driver.env_id, driver.env_kwargs, record)  # fmt: skip


def _env_options(driver: Driver) -> dict:
    """The core's options of the driver's env (its kwargs, less the track and interface)."""
    options = {k: v for k, v in driver.env_kwargs.items() if k not in ("track", "action_repeat")}
    options["randomize_start"] = True
    return options


# --- Running the suite --------------------------------------------------------------------


def _groups(names, options):
    """``[(names, params_of(k) for each, num_steps)]``: the circuits on one grid, each open
    track alone."""
    from f1_env.envs import core, rollout
    from f1_env.track import builtin as tracks

    loaded = [tracks.get(n) for n in names]
    closed = [t for t in loaded if t.closed]
    groups = [([t.name], [core.make_params(t, None, **options)]) for t in loaded if not t.closed]
    if closed:
        n = max(t.s_m.size for t in closed)
        stacked = core.make_params_set(closed, None, n_points=n, **options)
        groups.append(
            ([t.name for t in closed], [core.params_of(stacked, k) for k in range(len(closed))])
        )
    return [(ns, ps, max(rollout.max_steps(p) for p in ps)) for ns, ps in groups]


def run_driver(driver: Driver, names, bar=None) -> dict[str, dict]:
    """Per track: completed flags and lap times [s] (NaN when not completed) of the starts
    (:func:`agents.laps.evaluate`)."""
    out = {}
    for group, params, steps in _groups(names, _env_options(driver)):
        for name, p in zip(group, params):
            res = laps.evaluate(driver, p, STARTS, num_steps=steps)
            out[name] = {"completed": res.completed, "lap_s": np.asarray(res.lap_time_s, float)}
            if bar is not None:
                bar.set_postfix_str(f"{driver.name} {name}")
                bar.update(1)
    return out


def optimal_row(name: str) -> dict:
    """The optimal lap of the default car on ``name`` (:func:`f1_env.ocp.min_time_lap`, its
    defaults) as a row of ``agents/benchmark_optimal.json``. ``valid``: converged with a
    consistent gear schedule and faster than the QSS reference (a lap slower than the
    centreline's reference is no bound)."""
    import f1_env.ocp as optimal
    from f1_env.track import builtin as tracks

    t0 = time.perf_counter()
    lap = optimal.min_time_lap(tracks.get(name), None)
    consistent = bool(lap.options.get("gear_schedule_consistent"))
    valid = bool(lap.converged and consistent and lap.lap_time_s < lap.qss_lap_time_s)
    return dict(track=name, lap_time_s=lap.lap_time_s, valid=valid, status=lap.status,
                gear_schedule_consistent=consistent, qss_lap_time_s=lap.qss_lap_time_s,
                solve_wall_s=round(time.perf_counter() - t0, 1))  # fmt: skip


def solve_optimal(names) -> None:
    """Solve the optimal laps of ``names`` and merge them into the shipped file (progress
    shown; each solve is a few minutes)."""
    from f1_env.util import progress

    rows = {}
    if OPTIMAL_FILE.is_file():
        rows = {r["track"]: r for r in json.loads(OPTIMAL_FILE.read_text())["tracks"]}
    with progress.bar(total=len(names), desc="optimal laps", unit="track") as bar:
        for name in names:
            rows[name] = optimal_row(name)
            progress.write(json.dumps(rows[name]))
            write_optimal(rows)
            bar.update(1)


def write_optimal(rows: dict) -> None:
    from f1_env.util.atomic import replacing

    order = {n: i for i, n in enumerate(suite_tracks())}
    doc = dict(
        suite=SUITE,
        car="VehicleParams()",
        solver="f1_env.ocp.min_time_lap, its defaults",
        tracks=sorted(rows.values(), key=lambda r: order.get(r["track"], 99)),
    )
    with replacing(OPTIMAL_FILE, ".json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=2) + "\n")


def load_optimal() -> dict[str, float]:
    """Track -> the shipped optimal lap time [s] (converged, consistent gears, faster than
    the QSS reference); tracks without one are absent."""
    if not OPTIMAL_FILE.is_file():
        return {}
    rows = json.loads(OPTIMAL_FILE.read_text())["tracks"]
    return {r["track"]: r["lap_time_s"] for r in rows if r.get("valid")}


def _mean(x):
    return float(np.mean(x)) if len(x) else None


def track_rows(res: dict, qss: dict, optimal: dict) -> list[dict]:
    rows = []
    for name, r in res.items():
        q = qss[name]
        done, lap = r["completed"], r["lap_s"]
        mean = _mean(lap[done])
        q_mean = _mean(q["lap_s"][q["completed"]])
        both = bool(done.all() and q["completed"].all())
        opt = optimal.get(name)
        rows.append(
            dict(
                track=name,
                group=group_of(name),
                starts=len(done),
                completed=int(done.sum()),
                lap_times_s=[None if math.isnan(x) else float(x) for x in lap],
                mean_lap_time_s=mean,
                qss_driver_completed=int(q["completed"].sum()),
                qss_driver_mean_lap_time_s=q_mean,
                gap_to_qss_driver_pct=100.0 * (mean / q_mean - 1.0) if both else None,
                optimal_lap_time_s=opt,
                gap_to_optimal_pct=(
                    100.0 * (mean / opt - 1.0) if opt is not None and done.all() else None
                ),
            )
        )
    return rows


def summarize(rows: list[dict]) -> dict:
    starts = sum(r["starts"] for r in rows)
    gaps = [r["gap_to_qss_driver_pct"] for r in rows if r["gap_to_qss_driver_pct"] is not None]
    opt = [r["gap_to_optimal_pct"] for r in rows if r["gap_to_optimal_pct"] is not None]
    seed = next((r for r in rows if r["track"] == "seed_sector"), None)
    return dict(
        tracks=len(rows),
        completion_rate=sum(r["completed"] for r in rows) / starts if starts else None,
        tracks_completed=sum(r["completed"] == r["starts"] for r in rows),
        mean_gap_to_qss_driver_pct=_mean(gaps),
        faster_than_qss_driver=sum(g < 0 for g in gaps),
        tracks_with_qss_gap=len(gaps),
        mean_gap_to_optimal_pct=_mean(opt),
        tracks_with_optimal_gap=len(opt),
        seed_sector_mean_lap_time_s=seed["mean_lap_time_s"] if seed else None,
    )


def budget_of(driver: Driver) -> dict | None:
    """The training budget a shipped record states: env steps, wall time, machine."""
    rec = driver.record
    if not rec or "training" not in rec:
        return None
    t, src = rec["training"], rec.get("source_run", {})
    return dict(
        env_steps=t.get("shipped_timesteps") or t.get("total_timesteps"),
        wall_time_s=t.get("wall_time_s"),
        machine=", ".join(src.get("devices", [])) or None,
        platform=src.get("versions", {}).get("platform"),
    )


def result(driver: Driver, rows: list[dict], wall_s: float, full: bool) -> dict:
    return dict(
        suite=SUITE,
        complete_suite=full,
        driver=driver.name,
        policy=driver.spec,
        env_id=driver.env_id,
        env_kwargs=driver.env_kwargs,
        interface=driver.interface,
        action_repeat=driver.action_repeat,
        starts=list(STARTS),
        summary=summarize(rows),
        budget=budget_of(driver),
        tracks=rows,
        wall_time_s=round(wall_s, 1),
        date=datetime.date.today().isoformat(),
        machine=f"{platform.machine()}, {platform.system()}",
    )


# --- Tables -------------------------------------------------------------------------------

HEADER = (
    "| driver | env | laps completed | tracks completed | gap to the QSS driver "
    "(mean; faster on) | gap to the optimal lap (mean) | seed_sector | training budget |\n"
    "|---|---|---:|---:|---:|---:|---:|---|\n"
)


def _pct(x, n=None):
    if x is None:
        return "—"
    return f"{x:+.2f} %" + (f" ({n} tracks)" if n is not None else "")


def _tracks(n: int) -> str:
    return f"{n} track" + ("" if n == 1 else "s")


def markdown_row(res: dict) -> str:
    s, b = res["summary"], res.get("budget")
    from f1_env.envs import interfaces

    default = interfaces.get(res["interface"]).action_repeat
    env = res["env_id"] + (
        f", action_repeat={res['action_repeat']}"
        if res["env_id"] != "F1Lap-v0" and res["action_repeat"] != default
        else ""
    )
    budget = "—"
    if b and b.get("env_steps"):
        budget = f"{b['env_steps'] / 1e6:.1f} M env steps, {b['wall_time_s'] / 60:.0f} min"
    faster = f"{s['faster_than_qss_driver']}/{s['tracks_with_qss_gap']}"
    lap = s["seed_sector_mean_lap_time_s"]
    return (
        f"| {res['driver']} | `{env}` | {100 * s['completion_rate']:.0f} % | "
        f"{s['tracks_completed']}/{s['tracks']} | "
        f"{_pct(s['mean_gap_to_qss_driver_pct'])}; {faster} | "
        f"{_pct(s['mean_gap_to_optimal_pct'])} ({_tracks(s['tracks_with_optimal_gap'])}) | "
        f"{'—' if lap is None else f'{lap:.3f} s'} | {budget} |"
    )


def table(results: list[dict]) -> str:
    return HEADER + "\n".join(markdown_row(r) for r in results) + "\n"


# --- Command line -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BenchArgs:
    """The command line of ``f1lap-benchmark`` (:func:`agents.arguments.parse`)."""

    policies: tuple[str, ...] = dataclasses.field(
        default=(),
        metadata=dict(
            help="driver: qss, a shipped name (ppo, sac, ppo_scratch, any), an SB3 .zip or a "
            "train.py --out folder; repeatable",
            flag="--policy",
            action="append",
            metavar="POLICY",
        ),
    )
    out: Path = dataclasses.field(
        default=Path("results/benchmark"), metadata=dict(help="where NAME.json and NAME.md go")
    )
    tracks: tuple[str, ...] | None = dataclasses.field(
        default=None,
        metadata=dict(
            help="a part of the suite only (the result says it is not the whole)", nargs="+"
        ),
    )
    leaderboard: bool = dataclasses.field(
        default=False, metadata=dict(help="rebuild docs/leaderboard.md and the README's table")
    )
    solve_optimal: bool = dataclasses.field(
        default=False,
        metadata=dict(
            help="solve the optimal laps of the suite (or --tracks) into "
            "agents/benchmark_optimal.json (needs the optimal extra)"
        ),
    )


def parse_args(argv) -> BenchArgs:
    from agents import arguments

    description = __doc__.split("\n")[0]
    a = arguments.parse(
        BenchArgs, argv, prog="f1lap-benchmark", description=description, error=UsageError
    )
    if not a.leaderboard and not a.policies and not a.solve_optimal:
        raise UsageError(
            "give --policy DRIVER (qss, ppo, sac, ppo_scratch, any, a .zip) or --leaderboard"
        )
    if a.tracks is not None:
        bad = [t for t in a.tracks if t not in suite_tracks()]
        if bad:
            raise UsageError(
                f"--tracks: {', '.join(bad)} not in {SUITE} ({', '.join(suite_tracks())})"
            )
    return a


def run(policies, names, out: Path) -> list[dict]:
    from f1_env.util import progress
    from f1_env.util.atomic import replacing

    drivers = [resolve(p) for p in dict.fromkeys(policies)]  # bad input fails before work
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: {exc.strerror}") from None
    optimal = load_optimal()
    qss = resolve("qss")
    results = []
    full = tuple(names) == suite_tracks()
    with progress.bar(total=len(names) * (len(drivers) + 1), desc=SUITE, unit="track") as bar:
        t0 = time.perf_counter()
        qss_res = run_driver(qss, names, bar)
        qss_s = time.perf_counter() - t0
        for d in drivers:
            t0 = time.perf_counter()
            res = qss_res if d.name == "qss" else run_driver(d, names, bar)
            took = qss_s if d.name == "qss" else time.perf_counter() - t0
            rec = result(d, track_rows(res, qss_res, optimal), took, full)
            for suffix, text in ((".json", json.dumps(rec, indent=2) + "\n"),
                                 (".md", HEADER + markdown_row(rec) + "\n")):  # fmt: skip
                with replacing(out / f"{d.name}{suffix}", suffix) as tmp:
                    Path(tmp).write_text(text)
            progress.write(markdown_row(rec))
            results.append(rec)
    return results


def main(argv=None) -> int:
    from f1_env.util import jax_cache

    try:
        a = parse_args(sys.argv[1:] if argv is None else argv)
        if a.leaderboard:
            from agents import leaderboard

            leaderboard.write()
            return 0
        jax_cache.enable()
        if a.solve_optimal:
            solve_optimal(tuple(a.tracks) if a.tracks else suite_tracks())
            return 0
        run(a.policies, tuple(a.tracks) if a.tracks else suite_tracks(), a.out)
    except UsageError as exc:
        print(f"f1lap-benchmark: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("f1lap-benchmark: interrupted", file=sys.stderr)
        return 130
    return 0


def console_main() -> None:
    sys.exit(main())


if __name__ == "__main__":
    console_main()
