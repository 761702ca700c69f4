"""rejax's PPO learning on F1Lap through the gymnax adapter (:mod:`f1_env.gymnax`).

    python benchmarks/gymnax_learning.py                  # about 5 minutes on 2 cores
    python benchmarks/gymnax_learning.py --total-decisions 65536 --out /tmp/quick

``rejax.PPO.create(env=env, env_params=env_params, ...)`` with ``env, env_params =
f1_env.gymnax.make(env_id, track=...)`` and nothing else of F1Lap's: the training loop, the
networks and the evaluation (rejax's default callback: 128 episodes every ``eval_freq``
decisions, actions sampled from the policy) are rejax's. Writes the learning curve to
``<out>/learning_curve.csv`` (one row per evaluation: decisions and env steps trained, mean,
std, min and max of the return [s], mean episode length [decisions]) and
``<out>/learning_curve.png`` (with matplotlib), and prints it with the compile and training
times and, for scale, the return of the zero command (on ``F1LapCommands-v0``, the QSS driver
alone).

Under ``reward="qss_delta"`` a return is seconds gained on the QSS reference: a completed lap
scores the reference time minus the lap time, a crash forfeits the reference time still to go
and 5 s. A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.util import jax_cache


@dataclasses.dataclass(frozen=True)
class Args:
    """The run's settings (every one a command-line option: ``--total-decisions``, ...)."""

    env_id: str = "F1LapCommands-v0"  # an id of f1_env.gymnax.ENV_IDS
    track: str = "seed_sector"  # a built-in track
    seed: int = 0  # the PRNG key of the whole run (rejax's train(PRNGKey(seed)))
    total_decisions: int = 655_360  # rejax's total_timesteps: env.step calls over all envs
    eval_every: int = 65_536  # rejax's eval_freq [decisions]
    num_envs: int = 16  # parallel envs (vmapped)
    num_steps: int = 64  # decisions per env per PPO iteration
    num_epochs: int = 4  # PPO epochs per iteration
    num_minibatches: int = 8  # minibatches per epoch
    learning_rate: float = 3e-4  # Adam step size
    gamma: float = 0.99  # discount per decision
    ent_coef: float = 0.0  # entropy bonus
    out: str = "results/gymnax"  # folder for learning_curve.csv and learning_curve.png


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default
        )
    return Args(**vars(parser.parse_args()))


def zero_command_return(env, env_params) -> tuple[float, int]:
    """(return, decisions) of one episode of the zero action from ``reset(PRNGKey(0))``."""

    def body(carry, _):
        state, total, over = carry
        _, state, reward, done, _ = env.step_env(None, state, jnp.zeros(3), env_params)
        return (state, total + jnp.where(over, 0.0, reward), over | done), over

    _, state = env.reset(jax.random.PRNGKey(0), env_params)
    run = jax.jit(
        lambda s: jax.lax.scan(body, (s, 0.0, False), None, env_params.max_steps_in_episode)
    )
    (_, total, _), over = run(state)
    return float(total), int(np.sum(~np.asarray(over)))


def write_curve(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def plot_curve(path: Path, rows: list[dict], args: Args, zero: float) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        return False
    x = np.array([r["env_steps"] for r in rows]) / 1e6
    mean = np.array([r["return_mean_s"] for r in rows])
    std = np.array([r["return_std_s"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.plot(x, mean, "o-", label="rejax PPO, mean of 128 episodes")
    ax.fill_between(x, mean - std, mean + std, alpha=0.25, label="+-1 std")
    ax.axhline(zero, color="k", ls="--", lw=1, label="zero command")
    ax.set_xlabel("env steps trained [millions] (50 Hz)")
    ax.set_ylabel("return [s gained on the QSS reference]")
    ax.set_title(f"{args.env_id} on {args.track}, seed {args.seed}")
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def main(args: Args) -> None:
    jax_cache.enable()
    import rejax

    import f1_env.gymnax

    env, env_params = f1_env.gymnax.make(args.env_id, track=args.track)
    algo = rejax.PPO.create(
        env=env,
        env_params=env_params,
        total_timesteps=args.total_decisions,
        eval_freq=args.eval_every,
        num_envs=args.num_envs,
        num_steps=args.num_steps,
        num_epochs=args.num_epochs,
        num_minibatches=args.num_minibatches,
        learning_rate=args.learning_rate,
        gamma=args.gamma,
        ent_coef=args.ent_coef,
        normalize_observations=True,
    )
    rng = jax.random.PRNGKey(args.seed)
    t0 = time.perf_counter()
    train = jax.jit(algo.train).lower(rng).compile()
    t1 = time.perf_counter()
    _, (lengths, returns) = jax.block_until_ready(train(rng))
    t2 = time.perf_counter()

    lengths, returns = np.asarray(lengths, float), np.asarray(returns, float)
    repeat = env.action_repeat
    rows = [
        dict(
            decisions=k * args.eval_every,
            env_steps=k * args.eval_every * repeat,
            return_mean_s=round(float(r.mean()), 3),
            return_std_s=round(float(r.std()), 3),
            return_min_s=round(float(r.min()), 3),
            return_max_s=round(float(r.max()), 3),
            length_mean=round(float(n.mean()), 1),
        )
        for k, (r, n) in enumerate(zip(returns, lengths))
    ]
    zero, zero_len = zero_command_return(env, env_params)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_curve(out / "learning_curve.csv", rows)
    plotted = plot_curve(out / "learning_curve.png", rows, args, zero)

    print(
        f"rejax {rejax_version()} PPO on {args.env_id} (track={args.track!r}, "
        f"action_repeat={repeat}), seed {args.seed}, {args.num_envs} envs, "
        f"{os.cpu_count()} CPU cores ({jax.devices()[0].platform})"
    )
    print(f"{'decisions':>10} {'env steps':>10} {'return [s]':>11} {'std':>6} {'length':>7}")
    for r in rows:
        print(
            f"{r['decisions']:>10} {r['env_steps']:>10} {r['return_mean_s']:>11.2f} "
            f"{r['return_std_s']:>6.2f} {r['length_mean']:>7.1f}"
        )
    total_steps = args.total_decisions * repeat
    print(
        f"start {rows[0]['return_mean_s']:.2f} s -> end {rows[-1]['return_mean_s']:.2f} s "
        f"(the zero command: {zero:.2f} s over {zero_len} decisions); "
        f"{args.total_decisions} decisions = {total_steps} env steps"
    )
    print(
        f"compile {t1 - t0:.1f} s, train and evaluate {t2 - t1:.1f} s "
        f"({args.total_decisions / (t2 - t1):.0f} decisions/s, "
        f"{total_steps / (t2 - t1):.0f} env steps/s, evaluations included)"
    )
    print(f"wrote {out / 'learning_curve.csv'}" + (" and learning_curve.png" if plotted else ""))


def rejax_version() -> str:
    from importlib.metadata import version

    return version("rejax")


if __name__ == "__main__":
    main(parse_args())
