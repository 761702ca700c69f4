"""Sweeps: a grid of (config override, seed) trials, each a normal ``train.py`` run, run as
Ray tasks.

    f1lap-sweep --out runs/lr --seeds 0 1 2 --set learning_rate=3e-4 --set learning_rate=1e-4 \\
        -- --algo ppo --backend jax --track short_circuit --timesteps 2000000

Everything after ``--`` is ``train.py``'s command line, shared by the trials; the sweep adds
``--config``, ``--seed`` / ``--seeds`` and ``--out``. Each ``--set`` is one variant of the
config: comma-separated ``key=value`` pairs (values read as YAML, nested keys with dots:
``env_kwargs.start=random``), written as an override file ``OUT/configs/<variant>.yaml`` whose
``base`` is the run's config (``--config`` after ``--``, else ``train.py``'s default). Without
``--set`` the sweep has one variant, the config itself. The sweep folder::

    OUT/configs/<variant>.yaml        the override file of each variant
    OUT/<variant>/seed_<k>/           each trial's run folder (run.json, models, curves)
    OUT/<variant>/seed_<k>/sweep.log  the trial's output
    OUT/summary.md, summary.json      one row a trial and one a variant, at the end

The trials run as Ray tasks (``ray.init()``: a local runtime by default, ``--address`` for a
cluster, whose nodes then need F1Lap installed and ``OUT`` on a shared file system), each in a
``train.py`` process of its own, ``--cpus-per-trial`` CPUs each (1: one trial per core); the
sweep prints a line as each trial ends. ``--local`` runs them one after another without Ray.
Running the same command again skips the finished trials, resumes the interrupted ones from
their checkpoint (the JAX backend's ``checkpoint.npz``) and runs the others again, the earlier
attempt's folder kept as ``seed_<k>.attempt<n>``. A failed trial is reported with the last
line of its log, and the sweep then exits 1. Ray is the ``ray`` extra; nothing else needs it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from agents import arguments, interrupts

SUMMARY_KEYS = ("variant", "seed", "status", "env_steps", "wall_time_s", "completion_rate",
                "mean_lap_time_s", "qss_driver_lap_time_s", "gap_to_qss_driver")  # fmt: skip
STOP_TIMEOUT_S = 300.0  # a stopped sweep waits this long for its running trials to save
OWN_FLAGS = ("--config", "--seed", "--seeds", "--out", "--resume")  # set per trial


class SweepError(ValueError):
    """A sweep that cannot start: the message names the argument."""


@dataclasses.dataclass
class SweepArgs:
    """Command-line arguments of ``f1lap-sweep`` (those of ``train.py`` follow ``--``)."""

    out: Path = dataclasses.field(metadata={"help": "the sweep folder"})
    seeds: list[int] | None = dataclasses.field(
        default=None, metadata={"help": "the seeds of every variant (default: 0)", "nargs": "+"}
    )
    set: tuple[str, ...] = dataclasses.field(
        default=(),
        metadata={
            "help": "one variant of the config: KEY=VALUE[,KEY=VALUE...] (repeat for more)",
            "action": "append",
            "metavar": "OVERRIDES",
        },
    )
    address: str | None = dataclasses.field(
        default=None,
        metadata={"help": "a Ray cluster's address (default: a local Ray runtime)"},
    )
    cpus_per_trial: float = dataclasses.field(
        default=1.0, metadata={"help": "CPUs Ray reserves for each trial"}
    )
    local: bool = dataclasses.field(
        default=False, metadata={"help": "run the trials one after another, without Ray"}
    )


@dataclasses.dataclass(frozen=True)
class Trial:
    """One run of the sweep: a variant's config, one seed, its folder and command."""

    variant: str
    seed: int
    config: Path
    folder: Path
    train_args: tuple[str, ...]
    backend: str

    def command(self, resume: Path | None = None) -> list[str]:
        seed_flag = (
            ["--seeds", str(self.seed)] if self.backend == "jax" else ["--seed", str(self.seed)]
        )
        extra = [] if resume is None else ["--resume", str(resume)]
        return [sys.executable, "-m", "agents.cli", *self.train_args, "--config", str(self.config),
                *seed_flag, "--out", str(self.folder), *extra]  # fmt: skip


def parse_overrides(text: str) -> dict[str, Any]:
    """``"a=1,env_kwargs.start=random"`` -> ``{"a": 1, "env_kwargs": {"start": "random"}}``."""
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in _top_level_parts(text))):
        key, eq, value = part.partition("=")
        if not eq or not re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*", key.strip()):
            raise SweepError(f"--set {text!r}: {part!r} is not KEY=VALUE")
        *parents, leaf = key.strip().split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SweepError(f"--set {text!r}: {key} is set twice")
        node[leaf] = _value(value)
    if not out:
        raise SweepError(f"--set {text!r}: no KEY=VALUE in it")
    return out


def _value(text: str):
    """A value read as YAML, and ``1e-4`` as a number (YAML 1.1 reads it as a string)."""
    value = yaml.safe_load(text)
    if isinstance(value, str) and re.fullmatch(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+", value):
        return float(value)
    return value


def _top_level_parts(text: str) -> list[str]:
    """``text`` cut at the commas outside brackets (a YAML list value keeps its commas)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += (ch in "[{") - (ch in "]}")
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    return [*parts, text[start:]]


def variant_name(text: str) -> str:
    """A folder name for the override text: ``learning_rate=1e-4`` -> ``learning_rate-1e-4``."""
    return re.sub(r"[^\w.+-]+", "-", text.replace("=", "-")).strip("-") or "base"


def plan(args: SweepArgs, train_argv: list[str]) -> list[Trial]:
    """The trials of the sweep, every input checked; writes the variants' override files."""
    from agents import cli

    for flag in OWN_FLAGS[1:]:
        if any(a == flag or a.startswith(flag + "=") for a in train_argv):
            raise SweepError(f"{flag} after --: the sweep sets it for each trial")
    try:
        targs = cli.parse_args(train_argv)
        cli.check_args(targs)
    except cli.UsageError as exc:
        raise SweepError(f"train.py arguments after --: {exc}") from None
    seeds = [0] if args.seeds is None else args.seeds
    if len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
        raise SweepError(f"--seeds {' '.join(map(str, seeds))}: distinct seeds >= 0")
    base = Path(cli.default_config(targs)).resolve()
    rest = _without_config(train_argv)
    out = Path(args.out)
    variants: list[tuple[str, Path]] = []
    if not args.set:
        variants.append(("base", base))
    names = [variant_name(t) for t in args.set]
    if len(set(names)) != len(names):
        raise SweepError("--set: two variants are the same")
    for text, name in zip(args.set, names):
        overrides = parse_overrides(text)
        path = out / "configs" / f"{name}.yaml"
        entry = {"base": str(base), **overrides}
        doc = {targs.algo: {"F1Lap-v0": entry}}
        _write_override(path, doc, targs.backend)
        variants.append((name, path))
    return [
        Trial(name, s, path, out / name / f"seed_{s}", tuple(rest), targs.backend)
        for name, path in variants
        for s in seeds
    ]


def _without_config(argv: list[str]) -> list[str]:
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--config":
            skip = True
        elif not a.startswith("--config="):
            out.append(a)
    return out


def _write_override(path: Path, doc: dict, backend: str) -> None:
    """The override file, loaded as its trainer will load it before any trial runs."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(doc, sort_keys=False)
    if path.exists() and path.read_text() != text:
        raise SweepError(f"{path} holds another override: a sweep folder is for one sweep")
    path.write_text(text)
    (algo,) = doc
    try:
        if backend == "jax":
            from agents.jaxrl.run import load_config

            load_config(path, algo)
        else:
            from agents.sb3.training import load_hyperparams

            load_hyperparams(path, algo)
    except ValueError as exc:  # ConfigError, RunError
        raise SweepError(str(exc)) from None


# --- Running a trial (in a Ray task or in this process) ------------------------------------


def run_record(folder: Path) -> dict | None:
    """The run's ``run.json``, or None when there is none (or it cannot be read)."""
    try:
        return json.loads((Path(folder) / "run.json").read_text())
    except (OSError, ValueError):
        return None


def run_trial(trial: Trial) -> dict:
    """Run ``trial`` to its end (or skip it when finished); returns its summary row. A
    finished trial is skipped, an interrupted one resumed from its checkpoint, any other
    started again with the earlier folder kept as ``seed_<k>.attempt<n>``."""
    record = run_record(trial.folder)
    resume = None
    if record is not None and record.get("status") == "finished":
        return summary_row(trial, record, skipped=True)
    checkpoint = trial.folder / "checkpoint.npz"
    if (
        record is not None
        and record.get("status") in ("interrupted", "terminated")
        and (checkpoint.is_file() and trial.backend == "jax")
    ):
        resume = checkpoint
    elif trial.folder.exists():
        n = 1
        while trial.folder.with_name(f"{trial.folder.name}.attempt{n}").exists():
            n += 1
        trial.folder.rename(trial.folder.with_name(f"{trial.folder.name}.attempt{n}"))
    trial.folder.mkdir(parents=True, exist_ok=True)
    log_path = trial.folder / "sweep.log"
    started = time.time()
    with open(log_path, "a") as log:
        proc = subprocess.Popen(
            trial.command(resume),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            start_new_session=True,
        )  # fmt: skip  (a new session: a Ctrl-C reaches the sweep, which passes one signal on)
        try:
            code = proc.wait()
        except BaseException:  # the sweep stopped: the run saves itself, then ends
            proc.send_signal(signal.SIGTERM)
            proc.wait()
            raise
    row = summary_row(trial, run_record(trial.folder))
    row["wall_time_s"] = row["wall_time_s"] or round(time.time() - started, 1)
    if code != 0:
        row["status"] = f"failed (exit {code})"
        row["error"] = _last_line(log_path)
    return row


def _last_line(path: Path) -> str:
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def summary_row(trial: Trial, record: dict | None, skipped: bool = False) -> dict:
    """The trial's line of the summary, from its ``run.json``: status, budget, and its best
    evaluation on the training track against the QSS driver's lap."""
    record = record or {}
    best = record.get("best_evaluation") or {}
    lap = best.get("mean_lap_time_s")
    qss = record.get("qss_driver_lap_time_s")
    gap = lap / qss - 1.0 if lap is not None and qss else None
    return {
        "variant": trial.variant,
        "seed": trial.seed,
        "status": record.get("status", "not run") + (" (earlier)" if skipped else ""),
        "env_steps": record.get("timesteps"),
        "wall_time_s": record.get("wall_time_s"),
        "completion_rate": best.get("completion_rate"),
        "mean_lap_time_s": lap,
        "qss_driver_lap_time_s": qss,
        "gap_to_qss_driver": gap,
        "folder": str(trial.folder),
    }


# --- The sweep ------------------------------------------------------------------------------


def run_sweep(trials: list[Trial], *, local: bool, address: str | None, cpus: float) -> list[dict]:
    """Every trial's summary row, in the order of ``trials``; prints a line as each ends."""
    rows: dict[int, dict] = {}

    def report(i: int, row: dict) -> None:
        rows[i] = row
        lap = row["mean_lap_time_s"]
        tail = f", mean lap {lap:.3f} s" if lap is not None else ""
        error = f": {row['error']}" if row.get("error") else ""
        print(f"[{len(rows)}/{len(trials)}] {row['variant']} seed {row['seed']}: "
              f"{row['status']}{tail}{error}", flush=True)  # fmt: skip

    if local:
        for i, trial in enumerate(trials):
            report(i, run_trial(trial))
        return [rows[i] for i in range(len(trials))]
    try:
        import ray
    except ImportError:
        raise SweepError("Ray is not installed: pip install 'f1lap[ray]', or --local") from None
    root = str(Path(__file__).resolve().parents[1])
    try:
        ray.init(address=address, runtime_env={"env_vars": {"PYTHONPATH": root}},
                 include_dashboard=False, log_to_driver=False)  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - Ray raises plain Exceptions here
        where = f"--address {address}" if address else "a local Ray runtime"
        raise SweepError(f"{where}: {str(exc).splitlines()[0]}") from None
    try:
        remote = ray.remote(num_cpus=cpus)(run_trial)
        refs = {remote.remote(t): i for i, t in enumerate(trials)}
        print(f"{len(trials)} trials on Ray ({ray.cluster_resources().get('CPU', 0):g} CPUs, "
              f"{cpus:g} a trial)", flush=True)  # fmt: skip
        waiting = list(refs)
        try:
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                for ref in done:
                    report(refs[ref], ray.get(ref))
        except (KeyboardInterrupt, interrupts.Terminated):  # each running run saves itself
            for ref in waiting:
                ray.cancel(ref)
            ray.wait(waiting, num_returns=len(waiting), timeout=STOP_TIMEOUT_S)
            raise
    finally:
        ray.shutdown()
    return [rows[i] for i in range(len(trials))]


def aggregate(rows: list[dict]) -> list[dict]:
    """One line a variant: its seeds' laps completed and mean lap time (mean, min, max) and
    the gap of the mean to the QSS driver."""
    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        laps = [r["mean_lap_time_s"] for r in mine if r["mean_lap_time_s"] is not None]
        gaps = [r["gap_to_qss_driver"] for r in mine if r["gap_to_qss_driver"] is not None]
        rates = [r["completion_rate"] for r in mine if r["completion_rate"] is not None]
        out.append({
            "variant": variant,
            "seeds": len(mine),
            "finished": sum(r["status"].startswith("finished") for r in mine),
            "completion_rate": sum(rates) / len(rates) if rates else None,
            "lapping_seeds": len(laps),
            "mean_lap_time_s": sum(laps) / len(laps) if laps else None,
            "min_lap_time_s": min(laps) if laps else None,
            "max_lap_time_s": max(laps) if laps else None,
            "gap_to_qss_driver": sum(gaps) / len(gaps) if gaps else None,
            "env_steps": sum(r["env_steps"] or 0 for r in mine),
            "wall_time_s": sum(r["wall_time_s"] or 0 for r in mine),
        })  # fmt: skip
    return out


def _cell(x, fmt: str = "{:.3f}") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return fmt.format(x) if isinstance(x, float) else str(x)


def _steps(n: int) -> str:
    return f"{n / 1e6:.1f} M" if n >= 100_000 else f"{n:,}"


def summary_markdown(rows: list[dict], variants: list[dict]) -> str:
    """The two tables of ``summary.md``: the variants, then the trials."""
    pct = "{:+.2%}"
    lines = [
        "| variant | seeds finished | laps completed | mean lap [s] (min-max) | gap to the QSS "
        "driver | training budget |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for v in variants:
        span = (f" ({v['min_lap_time_s']:.3f}-{v['max_lap_time_s']:.3f})"
                if v["mean_lap_time_s"] is not None else "")  # fmt: skip
        lines.append(
            f"| {v['variant']} | {v['finished']}/{v['seeds']} "
            f"| {_cell(v['completion_rate'], '{:.0%}')} "
            f"| {_cell(v['mean_lap_time_s'])}{span} | {_cell(v['gap_to_qss_driver'], pct)} "
            f"| {_steps(v['env_steps'])} env steps, {v['wall_time_s'] / 60:.1f} min |"
        )
    lines += [
        "",
        "| variant | seed | status | env steps | wall time [s] | laps completed | mean lap [s] "
        "| gap to the QSS driver |",
        "|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['seed']} | {r['status']} | {_cell(r['env_steps'])} "
            f"| {_cell(r['wall_time_s'], '{:.0f}')} | {_cell(r['completion_rate'], '{:.0%}')} "
            f"| {_cell(r['mean_lap_time_s'])} | {_cell(r['gap_to_qss_driver'], pct)} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    own, train_argv = argv[:cut], argv[cut + 1 :]
    args = arguments.parse(SweepArgs, own, prog="f1lap-sweep", description=__doc__.splitlines()[0],
                           error=SweepError)  # fmt: skip
    trials = plan(args, train_argv)
    rows = run_sweep(trials, local=args.local, address=args.address, cpus=args.cpus_per_trial)
    variants = aggregate(rows)
    text = summary_markdown(rows, variants)
    out = Path(args.out)
    (out / "summary.md").write_text(text)
    (out / "summary.json").write_text(json.dumps({"variants": variants, "trials": rows}, indent=1))
    print(text, end="")
    failed = [r for r in rows if r["status"].startswith("failed")]
    return 1 if failed else 0


def console_main() -> None:
    """``f1lap-sweep``: bad input exits 2 with one line."""
    try:
        with interrupts.signals_raised():  # SIGTERM, too, stops the trials' runs cleanly
            sys.exit(main())
    except interrupts.Terminated:
        print("f1lap-sweep: terminated; run the same command again to go on", file=sys.stderr)
        sys.exit(143)
    except SweepError as exc:
        print(f"f1lap-sweep: error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("f1lap-sweep: interrupted; run the same command again to go on", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    console_main()
