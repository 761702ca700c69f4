"""A JAX run's budget in training updates: how many a ``--timesteps`` budget is, and the
host calls (chunks of ``updates_per_call`` updates, the last cut to fit) that train to it."""

from __future__ import annotations

import dataclasses


class BudgetError(ValueError):
    """A budget that is not a whole number of training updates (the message names the
    nearest budgets that are)."""


def describe_update(cfg) -> str:
    """What one update of ``cfg`` is made of, in env steps."""
    if hasattr(cfg, "num_steps"):  # PPO: a rollout of num_steps decisions per env
        parts = f"num_envs {cfg.num_envs} x num_steps {cfg.num_steps}"
    else:  # SAC: one decision per env
        parts = f"num_envs {cfg.num_envs}"
    return f"{parts} x action_repeat {cfg.action_repeat}"


def updates_for(timesteps: int, cfg, flag: str = "--timesteps") -> int:
    """The updates of exactly ``timesteps`` env steps; raises :class:`BudgetError` naming
    the nearest whole budgets when there is no such number."""
    per = cfg.env_steps_per_update
    if timesteps % per == 0 and timesteps > 0:
        return timesteps // per
    below, above = (timesteps // per) * per, (timesteps // per + 1) * per
    nearest = f"{below} or {above}" if below > 0 else f"{above}"
    raise BudgetError(
        f"{flag} {timesteps}: a run trains whole updates of {per} env steps "
        f"({describe_update(cfg)}); the nearest budget that is: {nearest}"
    )


def updates_within(timesteps: int, cfg, what: str = "n_timesteps") -> int:
    """The whole updates that fit in ``timesteps`` env steps: a default budget taken from a
    config, which need not be a multiple of one update; :class:`BudgetError` when not even
    one fits."""
    per = cfg.env_steps_per_update
    if timesteps < per:
        raise BudgetError(
            f"{what} {timesteps}: less than one update of {per} env steps ({describe_update(cfg)})"
        )
    return timesteps // per


@dataclasses.dataclass(frozen=True)
class Budget:
    """Training updates from ``start_update`` to ``total_updates``, ``updates_per_call`` per
    host call."""

    total_updates: int
    env_steps_per_update: int
    updates_per_call: int
    start_update: int = 0

    @property
    def total_timesteps(self) -> int:
        return self.total_updates * self.env_steps_per_update

    def chunk_length(self, update: int) -> int:
        """The updates of the host call that starts after ``update`` updates: a whole chunk,
        or what is left of the budget."""
        return min(self.updates_per_call, self.total_updates - update)

    def chunks(self) -> list[int]:
        """The length of every host call from ``start_update`` to the end."""
        out, update = [], self.start_update
        while update < self.total_updates:
            out.append(self.chunk_length(update))
            update += out[-1]
        return out
