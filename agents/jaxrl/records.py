"""What a JAX run writes about itself: each seed's evaluations, ``run.json``, ``curve.csv``,
the learning curves and the TensorBoard scalars (:class:`RunLog`)."""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.sb3.training import write_json as write_json_atomic
from f1_env.util.atomic import replacing

CURVE_FIELDS = (
    "timesteps",
    "wall_time_s",
    "completion_rate",
    "mean_progress",
    "mean_lap_time_s",
    "best_lap_time_s",
    "episodes",
)


@dataclasses.dataclass
class SeedRecord:
    """What one seed's folder records."""

    seed: int
    folder: Path
    evaluations: list = dataclasses.field(default_factory=list)
    best: dict | None = None


def evaluation(timesteps, wall_s, completed, lap_s, progress) -> dict:
    """One evaluation's record: completion rate, lap times [s], progress."""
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


def score(ev: dict) -> tuple[float, float]:
    """The order of evaluations: completion rate, then mean lap time."""
    lap = ev["mean_lap_time_s"]
    return (ev["completion_rate"], -lap if lap is not None else -math.inf)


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


def write_curve_csv(rec: SeedRecord) -> None:
    path = rec.folder / "curve.csv"
    with replacing(path, ".csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(CURVE_FIELDS))
        w.writeheader()
        for ev in rec.evaluations:
            w.writerow({k: ev.get(k) for k in w.fieldnames})


class RunLog:
    """The run's records: ``record`` (the run-wide part of every ``run.json``), each seed's
    :class:`SeedRecord`, the wall clock (continued from a resumed run's) and TensorBoard.
    With ``writes=False`` (the other processes of a multi-process run) it keeps the records
    and writes nothing."""

    def __init__(self, record: dict[str, Any], records: list[SeedRecord], out: Path, *,
                 wall_offset_s: float, qss_driver_lap_s: float, title: str,
                 writes: bool = True):  # fmt: skip
        self.record, self.records, self.out = record, records, out
        self.wall_offset_s, self.qss_driver_lap_s, self.title = (
            wall_offset_s,
            qss_driver_lap_s,
            title,
        )
        self.started = time.time()
        self.writes = writes
        if writes:
            from torch.utils.tensorboard import SummaryWriter

            self.writers = [SummaryWriter(str(out / "tb" / f"seed_{r.seed}")) for r in records]
        else:
            self.writers = [_NoWriter() for _ in records]

    def wall(self) -> float:
        """Wall time of the run [s], a resumed run's before it included."""
        return self.wall_offset_s + time.time() - self.started

    def log_metrics(self, metrics: dict, steps: int) -> None:
        """A chunk's training metrics (each (seeds, updates)) as TensorBoard scalars."""
        for i, w in enumerate(self.writers):
            for k, v in metrics.items():
                finite = np.asarray(v[i])[np.isfinite(v[i])]  # SAC's collect-only chunks
                if finite.size:  # have no losses
                    w.add_scalar(f"train/{k}", float(finite.mean()), steps)

    def add_evaluation(self, i: int, ev: dict) -> bool:
        """Record seed ``i``'s evaluation; True when it is the seed's best so far."""
        rec = self.records[i]
        rec.evaluations.append(ev)
        steps = ev["timesteps"]
        self.writers[i].add_scalar("eval/completion_rate", ev["completion_rate"], steps)
        if ev["mean_lap_time_s"] is not None:
            self.writers[i].add_scalar("eval/mean_lap_time_s", ev["mean_lap_time_s"], steps)
        if rec.best is None or score(ev) > score(rec.best):
            rec.best = ev
            return True
        return False

    def write(self, status: str, timesteps: int, trained_steps: int) -> None:
        """Every seed's ``run.json`` and ``curve.csv``, the summary of several seeds, and
        the learning curves; ``trained_steps``: env steps per seed trained in this session."""
        record, records = self.record, self.records
        if not self.writes:
            return
        record["status"] = status
        record["wall_time_s"] = round(self.wall(), 1)
        record["timesteps"] = int(timesteps)
        record["steps_per_s_per_seed"] = round(
            trained_steps / max(time.time() - self.started, 1e-9), 1
        )
        record["env_steps_per_s"] = record["steps_per_s_per_seed"] * len(records)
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
            write_curve_csv(rec)
        if len(records) > 1:
            results = [
                dict(
                    seed=r.seed,
                    best_evaluation=r.best,
                    last_evaluation=r.evaluations[-1] if r.evaluations else None,
                )
                for r in records
            ]
            write_json_atomic(dict(record, results=results), self.out / "run.json")
        for rec in records:
            plot_curves([rec], self.qss_driver_lap_s, rec.folder / "learning_curve.png",
                        f"{self.title}, seed {rec.seed}")  # fmt: skip
        if len(records) > 1:
            plot_curves(records, self.qss_driver_lap_s, self.out / "learning_curve.png",
                        f"{self.title}, {len(records)} seeds")  # fmt: skip

    def close(self) -> None:
        for w in self.writers:
            w.close()


class _NoWriter:
    """TensorBoard's writer that writes nothing."""

    def add_scalar(self, *args, **kwargs) -> None:
        pass

    def close(self) -> None:
        pass
