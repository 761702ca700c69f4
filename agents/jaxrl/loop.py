"""The training loop of a JAX run: host calls of the jitted training chunk, evaluations,
exports and checkpoints, and the end of the run, however it comes (:class:`Training`).

The chunk is jitted with its input state donated: once it is called, only its output is a
state. Signals are therefore taken between chunks (:func:`agents.interrupts.deferred`), and
the end of a run saves the last state a chunk returned: the run stopped by a signal is
evaluated, exported and checkpointed as a finished one is, and its ``run.json`` says how it
ended ("finished", "interrupted", "terminated" or "failed", with the error).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable

from agents import interrupts
from agents.drivers import save_with_env
from agents.jaxrl import distributed
from agents.jaxrl.budget import Budget
from agents.jaxrl.checkpoints import BACKEND, intact, save_checkpoint
from agents.jaxrl.records import RunLog, evaluation
from f1_env.util.atomic import replacing

STATUS_OF_SIGNAL = {KeyboardInterrupt: "interrupted", interrupts.Terminated: "terminated"}


@dataclasses.dataclass
class Training:
    """A run's moving parts: the algorithm module (``learner``: :mod:`agents.jaxrl.ppo` or
    :mod:`agents.jaxrl.sac`), its config, the budget, the chunk of each length
    (``make_chunk(length)``), the evaluation, the records, and where the models go."""

    learner: Any
    cfg: Any
    algo: str
    budget: Budget
    make_chunk: Callable[[int], Callable]
    evaluate: Callable
    log: RunLog
    spaces_env: Any  # an F1LapEnv: the spaces of the exported models
    driven: dict  # the env the exported models drive (agents.drivers.env_record)
    out: Path
    eval_freq: int
    checkpoint_freq: int
    verbose: int = 1
    state: Any = None
    update: int = 0
    _chunks: dict = dataclasses.field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Env steps per seed trained so far."""
        return self.update * self.cfg.env_steps_per_update

    def chunk(self, length: int):
        if length not in self._chunks:
            self._chunks[length] = self.make_chunk(length)
        return self._chunks[length]

    # --- Pieces -----------------------------------------------------------------------

    def export(self, i: int, name: str) -> None:
        """Seed ``i``'s policy as an SB3 zip ``name`` in its folder (by the writing process:
        the networks are replicated)."""
        if not distributed.writer():
            return
        net = self.learner.unstack(distributed.to_host(self.state.net), i)
        stats = self.learner.unstack(distributed.to_host(self.state.stats), i)
        model = self.learner.to_sb3(net, stats, self.cfg, self.spaces_env)
        with replacing(self.log.records[i].folder / name, ".zip") as tmp:
            save_with_env(model, tmp, **self.driven)

    def evaluate_now(self) -> None:
        """Evaluate every seed's deterministic policy; export each seed's new best."""
        results = self.evaluate(self.state.net, self.state.stats)
        completed, lap, progress = distributed.to_host(results)
        for i, rec in enumerate(self.log.records):
            ev = evaluation(self.steps, self.log.wall(), completed[i], lap[i], progress[i])
            if self.log.add_evaluation(i, ev):
                self.export(i, "best_model.zip")
            if self.verbose:
                lap_txt = "-" if ev["mean_lap_time_s"] is None else f"{ev['mean_lap_time_s']:.3f} s"
                print(
                    f"seed {rec.seed} @ {self.steps / 1e6:.1f} M steps, {self.log.wall():.0f} s: "
                    f"completed {ev['completion_rate']:.0%}, mean lap {lap_txt}, "
                    f"distance {ev['mean_progress']:.0%}",
                    flush=True,
                )

    def evaluated_now(self) -> bool:
        return all(r.evaluations and r.evaluations[-1]["timesteps"] == self.steps
                   for r in self.log.records)  # fmt: skip

    def checkpoint(self) -> None:
        records = self.log.records
        meta = dict(
            backend=BACKEND,
            algo=self.algo,
            seeds=[r.seed for r in records],
            updates=int(self.update),
            hyperparams=dataclasses.asdict(self.cfg),
            wall_time_s=self.log.wall(),
            records=[dict(evaluations=r.evaluations, best=r.best) for r in records],
        )
        state = distributed.to_host(self.state)  # every process: the env batch is gathered
        if distributed.writer():
            save_checkpoint(self.out / "checkpoint.npz", state, meta)

    def write(self, status: str) -> None:
        trained = (self.update - self.budget.start_update) * self.cfg.env_steps_per_update
        self.log.write(status, self.steps, trained)

    # --- The loop and its end -------------------------------------------------------------

    def loop(self) -> None:
        """Train to the budget, or until a signal is pending (checked between chunks)."""
        steps_per_chunk = self.cfg.updates_per_call * self.cfg.env_steps_per_update
        next_eval = self.steps + (self.eval_freq or math.inf)  # 0: at the end only
        next_ckpt = self.steps + (self.checkpoint_freq or math.inf)
        while self.update < self.budget.total_updates and interrupts.pending() is None:
            length = self.budget.chunk_length(self.update)
            self.state, metrics = self.chunk(length)(self.state)
            self.update += length
            self.log.log_metrics(distributed.to_host(metrics), self.steps)
            if interrupts.pending() is not None:
                break  # the end of the run evaluates and saves this state
            if self.steps >= next_eval or self.update >= self.budget.total_updates:
                next_eval = self.steps + max(self.eval_freq or math.inf, steps_per_chunk)
                self.evaluate_now()
                self.write("running")
            if self.steps >= next_ckpt:
                next_ckpt = self.steps + self.checkpoint_freq
                self.checkpoint()

    def train(self, state) -> dict:
        """Run :meth:`loop` from ``state`` and save the end: the last state a chunk returned
        evaluated (unless the run failed), every seed's ``final_model.zip``, the checkpoint and
        the records. Raises the stopping signal's exception (KeyboardInterrupt or
        :class:`agents.interrupts.Terminated`) or the failure once that is written; returns
        the record of a finished run."""
        self.state, self.update = state, self.budget.start_update
        self.write("running")
        failure = None
        try:
            self.loop()
        except Exception as exc:  # noqa: BLE001 - recorded, then raised again
            failure = exc
        stopped = interrupts.pending() if self.update < self.budget.total_updates else None
        if failure is not None:
            status = "failed"
            self.log.record["error"] = f"{type(failure).__name__}: {failure}".splitlines()[0]
        elif stopped is not None:
            status = STATUS_OF_SIGNAL[type(stopped)]
        else:
            status = "finished"
        self.save_end(status, evaluate=failure is None)
        self.log.close()
        self.spaces_env.close()
        if failure is not None:
            raise failure
        if stopped is not None:
            raise stopped  # saved: the caller exits with the signal's status
        return self.log.record

    def save_end(self, status: str, evaluate: bool) -> None:
        """The end of the run in its folder: with the state intact, its evaluation (if it
        has none yet), the final models and the checkpoint; then the records."""
        if not intact(self.state):  # a failure inside the chunk, after the donation
            self.log.record["state_lost"] = (
                "the training state was lost in the failed chunk; checkpoint.npz and the "
                "models are those saved before it"
            )
            self.write(status)
            return
        if evaluate and not self.evaluated_now():
            self.evaluate_now()
        for i in range(len(self.log.records)):
            self.export(i, "final_model.zip")
        self.checkpoint()
        self.write(status)
