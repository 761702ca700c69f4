"""Setup sensitivities and a gradient-based setup optimisation on the QSS lap time.

1. **Sensitivity table and bar chart**: ``dT/dp * p`` for every float parameter of the car
   (seconds of QSS lap time per 100 % change of the parameter, first order), from one
   ``jax.grad`` of :func:`f1_env.reference.qss.lap_time`.
2. **Optimisation** (optax Adam) of three bounded setup parameters on the QSS lap time:
   brake bias, aero balance, and a wing level that trades downforce for drag
   (``C_L A = C_L A_0 (1 + w)``, ``C_D A = C_D A_0 + C_L A_0 w / LD_MARGINAL``: the extra
   downforce of a steeper wing costs drag at a marginal lift/drag ratio of 2.5, below the
   car's overall 3.2). Bounds enter through a sigmoid: ``p = lo + (hi - lo) sigmoid(z)``.
3. **Verification**: the QSS lap time before and after, the predicted gain, and the gain
   re-simulated with the closed-loop QSS driver rebuilt for each setup (the run of
   :func:`f1_env.envs.simulate.simulate_lap`, as
   :func:`f1_env.envs.closed_loop.closed_loop_lap_time_fn`).

Runs in float64. ``python examples/optimise_setup.py --out results/optimise_setup.png``;
``--json PATH`` also writes the numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import optax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from f1_env.envs import closed_loop
from f1_env.envs.qss_driver import QSSDriver
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss, sensitivity
from f1_env.track import builtin as tracks
from f1_env.util.atomic import replacing

LD_MARGINAL = 2.5  # lift/drag ratio of the downforce added or removed by the wing level


@dataclasses.dataclass(frozen=True)
class Bound:
    """A setup parameter optimised in ``[lo, hi]``."""

    name: str
    lo: float
    hi: float
    unit: str


# The bounds keep the car where the closed-loop QSS driver (tuned on the default car) holds
# the QSS reference: with 42 % front aero or less, or 20 % less downforce, it loses more in
# closed loop than the setup gains in QSS (front-limited entries it does not drive to the limit).
BOUNDS = (
    Bound("brakes.bias_front", 0.54, 0.64, "front share"),
    Bound("aero.balance_front", 0.43, 0.48, "front share"),
    Bound("wing_level", -0.10, 0.10, "x C_L A_0"),
)


@dataclasses.dataclass
class Args:
    """Command line of the example."""

    track: str = "seed_sector"  # built-in track (f1_env.track.builtin.names())
    steps: int = 25  # Adam steps
    learning_rate: float = 0.3  # Adam step in the unbounded coordinates z
    top: int = 20  # parameters shown in the bar chart (largest |dT/dp * p|)
    out: str = "results/optimise_setup.png"  # chart
    json: str | None = None  # also write the numbers here


def parse_args(argv=None) -> Args:
    d = Args()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--track", default=d.track, choices=tracks.names())
    ap.add_argument("--steps", type=int, default=d.steps)
    ap.add_argument("--learning-rate", type=float, default=d.learning_rate)
    ap.add_argument("--top", type=int, default=d.top)
    ap.add_argument("--out", default=d.out)
    ap.add_argument("--json", default=d.json)
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error("--steps must be >= 1")
    return Args(
        track=a.track,
        steps=a.steps,
        learning_rate=a.learning_rate,
        top=a.top,
        out=a.out,
        json=a.json,
    )


def setup_params(base: VehicleParams, x):
    """The car with the setup vector ``x`` = (brake bias, aero balance, wing level)."""
    cla0, cda0 = base.aero.downforce_area_m2, base.aero.drag_area_m2
    return base.replace(
        **{
            "brakes.bias_front": x[0],
            "aero.balance_front": x[1],
            "aero.downforce_area_m2": cla0 * (1.0 + x[2]),
            "aero.drag_area_m2": cda0 + cla0 * x[2] / LD_MARGINAL,
        }
    )


def _to_bounded(z):
    lo = jnp.asarray([b.lo for b in BOUNDS])
    hi = jnp.asarray([b.hi for b in BOUNDS])
    return lo + (hi - lo) * jax.nn.sigmoid(z)


def _to_free(x):
    lo = np.asarray([b.lo for b in BOUNDS])
    hi = np.asarray([b.hi for b in BOUNDS])
    u = (np.asarray(x) - lo) / (hi - lo)
    return jnp.asarray(np.log(u / (1.0 - u)))


def sensitivities(track, params):
    """``[(name, value, dT/dp, dT/dp * p)]`` for every float parameter, and the seconds the
    gradient took after compilation."""
    jax.block_until_ready(qss.lap_time_and_grad(track, params))  # compile
    t0 = time.perf_counter()
    _, g = jax.block_until_ready(qss.lap_time_and_grad(track, params))
    seconds = time.perf_counter() - t0
    values = sensitivity.gradient_table(params)
    grads = sensitivity.gradient_table(g)
    rows = [(n, values[n], grads[n], grads[n] * values[n]) for n in values]
    return rows, seconds


def optimise(track, base, args: Args):
    """Adam on the bounded setup vector; returns (x0, x_best, history of (x, lap time))."""
    x0 = np.asarray([float(base.brakes.bias_front), float(base.aero.balance_front), 0.0])

    def loss(z):
        p, pullback = jax.vjp(lambda z: setup_params(base, _to_bounded(z)), z)
        t, g = qss.lap_time_and_grad(track, p)  # the compiled backward pass, reused
        return t, pullback(g)[0]

    opt = optax.adam(args.learning_rate)
    z = _to_free(x0)
    state = opt.init(z)
    history = []
    for _ in range(args.steps):
        t, g = loss(z)
        history.append((np.asarray(_to_bounded(z)), float(t)))
        updates, state = opt.update(g, state)
        z = optax.apply_updates(z, updates)
    t, _ = loss(z)
    history.append((np.asarray(_to_bounded(z)), float(t)))
    best = min(history, key=lambda h: h[1])
    return x0, best[0], history


def plot(path, rows, history, top):
    from matplotlib.figure import Figure

    shown = sorted((r for r in rows if r[3] != 0.0), key=lambda r: abs(r[3]), reverse=True)[:top]
    fig = Figure(figsize=(11, 6.5), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=[1.6, 1])
    names = [r[0] for r in shown][::-1]
    vals = [r[3] for r in shown][::-1]
    ax.barh(names, vals, color=["#c0392b" if v > 0 else "#2471a3" for v in vals])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("dT/dp * p  [s per 100 % change]  (> 0: raising p costs time)")
    ax.set_title("QSS lap-time sensitivities")
    ax.tick_params(axis="y", labelsize=8)
    ax2.plot([h[1] for h in history], "o-", ms=3)
    ax2.set_xlabel("Adam step")
    ax2.set_ylabel("QSS lap time [s]")
    ax2.set_title("Setup optimisation (bias, balance, wing)")
    ax2.grid(alpha=0.3)
    with replacing(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    return path


def closed_loop_laps_s(track, base, setups) -> list[float]:
    """Closed-loop QSS-driver lap times [s] of each setup vector (one compiled batched run)."""
    fn = closed_loop.closed_loop_lap_time_fn(
        track, lambda p: QSSDriver(track, p).jax_policy, base, dtype=jnp.float64
    )
    laps = np.asarray(
        jax.jit(jax.vmap(lambda x: fn(setup_params(base, x))))(jnp.asarray(np.stack(setups)))
    )
    if not np.all(np.isfinite(laps)):
        raise RuntimeError(f"the QSS driver did not complete {track.name}: {laps}")
    return [float(t) for t in laps]


def main(argv=None) -> dict:
    args = parse_args(argv)
    track = tracks.get(args.track)
    base = VehicleParams().astype(jnp.float64)

    rows, grad_s = sensitivities(track, base)
    print(
        f"QSS lap-time sensitivities on {track.name} (gradient {1e3 * grad_s:.0f} ms "
        f"after compilation)"
    )
    print(f"  {'parameter':34s} {'value':>11s} {'dT/dp':>12s} {'dT/dp*p [s]':>12s}")
    for name, value, g, rel in sorted(rows, key=lambda r: abs(r[3]), reverse=True):
        print(f"  {name:34s} {value:11.4g} {g:12.4e} {rel:+12.4f}")

    x0, x1, history = optimise(track, base, args)
    p0, p1 = setup_params(base, jnp.asarray(x0)), setup_params(base, jnp.asarray(x1))
    t0, t1 = float(qss.lap_time(track, p0)), float(qss.lap_time(track, p1))
    print(
        "\nSetup optimisation (QSS lap time, optax Adam, "
        f"{args.steps} steps, lr {args.learning_rate}):"
    )
    for b, a, c in zip(BOUNDS, x0, x1):
        print(f"  {b.name:20s} {a:8.4f} -> {c:8.4f}   in [{b.lo}, {b.hi}] ({b.unit})")
    print(
        f"  C_L A {float(p0.aero.downforce_area_m2):.3f} -> "
        f"{float(p1.aero.downforce_area_m2):.3f} m^2, C_D A {float(p0.aero.drag_area_m2):.3f} "
        f"-> {float(p1.aero.drag_area_m2):.3f} m^2"
    )
    predicted = t0 - t1
    print(f"  QSS lap time {t0:.4f} s -> {t1:.4f} s: predicted gain {predicted:.4f} s")

    c0, c1 = closed_loop_laps_s(track, base, [x0, x1])
    resim = c0 - c1
    print(
        f"Re-simulated with the QSS driver: {c0:.4f} s -> {c1:.4f} s: gain {resim:.4f} s "
        f"({100 * resim / predicted:.0f} % of the predicted gain)"
    )

    plot(args.out, rows, history, args.top)
    print(f"chart: {args.out}")
    result = dict(
        track=track.name,
        gradient_s=grad_s,
        setup_names=[b.name for b in BOUNDS],
        setup_before=[float(v) for v in x0],
        setup_after=[float(v) for v in x1],
        qss_before_s=t0,
        qss_after_s=t1,
        predicted_gain_s=predicted,
        closed_loop_before_s=c0,
        closed_loop_after_s=c1,
        resimulated_gain_s=resim,
        history_s=[h[1] for h in history],
        sensitivities={r[0]: dict(value=r[1], grad=r[2], relative_s=r[3]) for r in rows},
    )
    if args.json:
        with replacing(args.json, ".json") as tmp:
            with open(tmp, "w") as f:
                json.dump(result, f, indent=1)
    return result


if __name__ == "__main__":
    main()
