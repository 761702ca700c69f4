"""Gradients of the lap time against central finite differences, and the setup example.

All checks run in float64 in one child interpreter (``jax_enable_x64`` on from the start, as in
``test_physics.py``), started when the module starts; it shares its compiled functions between
the checks:

* QSS: ``jax.grad(qss.lap_time)`` on ``seed_sector`` for every float parameter against central
  differences at relative steps 1e-4 and 1e-3. "Not tiny": ``|dT/dp * p| > 0.02 s`` (a 100 %
  change moves the 50 s lap by more than 20 ms). Those agree within 1 % at one of the two steps
  (the QSS is only piecewise smooth: a kink of a minimum inside the step spoils one of them).
* Closed loop: the QSS driver on ``seed_sector`` (driver and reference rebuilt from the
  parameters), ``d T / d bias_front`` by ``jax.grad`` against central differences at 1e-5 and at
  the seed's 1e-3, both within 1 %. The run is continuous in the parameters because the gearbox
  times each shift within the physics step (``f1_env.physics.powertrain.gearbox_update``); it is
  still only piecewise smooth (clipped controls, the friction ellipse), so the derivative ripples
  by a few per cent over 1e-4 of bias.
* The example ``examples/optimise_setup.py`` on a small budget: the lap improves, and the
  closed-loop re-simulation confirms the predicted gain.

``pytest -s tests/test_gradients.py`` prints the tables.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from f1_env.physics.params import VehicleParams
from f1_env.reference import sensitivity

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOT_TINY_S = 0.02  # |dT/dp * p| above this [s per 100 %]: the derivative is checked to 1 %

CHILD = textwrap.dedent("""
    import json, sys, time
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    sys.path.insert(0, %(root)r)
    sys.path.insert(0, %(root)r + "/examples")
    from f1_env.util import jax_cache
    jax_cache.enable()  # the suite's cache (conftest.py), named in the environment
    from f1_env.envs.qss_driver import QSSDriver
    from f1_env.envs.closed_loop import closed_loop_lap_time_fn
    from f1_env.reference import qss, sensitivity
    from f1_env.track import builtin as tracks
    from f1_env.physics.params import VehicleParams

    track = tracks.get("seed_sector")
    p = VehicleParams().astype(jnp.float64)
    timing = {}


    def qss_checks(png):
        import optimise_setup

        t0 = time.perf_counter()
        jax.block_until_ready(qss.lap_time_and_grad(track, p))
        timing["qss_grad_first_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        t, g = jax.block_until_ready(qss.lap_time_and_grad(track, p))
        grad_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        fd = sensitivity.central_differences(lambda q: qss.lap_time(track, q), p,
                                             rel_steps=(1e-4, 1e-3))
        timing["fd_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        example = optimise_setup.main(["--steps", "6", "--out", png])  # reuses the gradient
        timing["example_s"] = time.perf_counter() - t0
        return dict(lap_s=float(t), grad_s=grad_s, grad=sensitivity.gradient_table(g),
                    value=sensitivity.gradient_table(p), fd4={k: v[0] for k, v in fd.items()},
                    fd3={k: v[1] for k, v in fd.items()}, example=example)


    def closed_loop_checks():
        lap = closed_loop_lap_time_fn(
            track, lambda q: QSSDriver(track, q).jax_policy, p, dtype=jnp.float64)
        of_bias = lambda b: lap(p.replace(**{"brakes.bias_front": b}))
        # The differences take the laps from the same compiled program: a second program of
        # the whole lap (the forward pass alone) compiles for longer than the four runs take.
        value_and_grad = jax.jit(jax.value_and_grad(of_bias))
        b0 = 0.58
        t0 = time.perf_counter()
        jax.block_until_ready(value_and_grad(b0))
        timing["closed_loop_grad_first_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        lap0, gb = (float(x) for x in jax.block_until_ready(value_and_grad(b0)))
        grad_s = time.perf_counter() - t0
        steps = [1e-5, 1e-3]
        bs = [b0 + s * d for d in steps for s in (1.0, -1.0)]
        t0 = time.perf_counter()
        laps = [float(value_and_grad(b)[0]) for b in bs]
        timing["closed_loop_fd_s"] = time.perf_counter() - t0
        fd = {str(d): (laps[2 * i] - laps[2 * i + 1]) / (2 * d) for i, d in enumerate(steps)}
        return dict(lap_s=lap0, grad=gb, fd=fd, grad_s=grad_s)


    out = qss_checks(sys.argv[2]) if sys.argv[1] == "qss" else closed_loop_checks()
    out["timing"] = timing
    print("RESULT " + json.dumps(out))
""") % dict(root=ROOT)


def _start(*args):
    env = dict(os.environ, JAX_ENABLE_X64="1")
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def _collect(proc, timeout=900):
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    line = [ln for ln in out.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


@pytest.fixture(scope="module")
def child_out(tmp_path_factory):
    return str(tmp_path_factory.mktemp("gradients") / "optimise_setup.png")


@pytest.fixture(scope="module")
def children(child_out):
    """Both float64 children, started together so that they overlap."""
    procs = {"qss": _start("qss", child_out), "closed_loop": _start("closed_loop")}
    yield procs
    for proc in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def qss_results(children):
    return _collect(children["qss"])


@pytest.fixture(scope="module")
def closed_loop_results(children):
    return _collect(children["closed_loop"])


def _rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


@pytest.mark.slow
def test_qss_gradient_matches_finite_differences(qss_results):
    q = qss_results
    print(
        f"\nQSS lap {q['lap_s']:.4f} s on seed_sector; gradient {1e3 * q['grad_s']:.0f} ms "
        "after compilation"
    )
    print(
        f"  {'parameter':34s} {'dT/dp':>12s} {'FD 1e-4':>12s} {'FD 1e-3':>12s} {'rel err':>8s}"
        f" {'dT/dp*p [s]':>11s}"
    )
    failures = []
    for name in sensitivity.parameter_names():
        g, f4, f3, x = q["grad"][name], q["fd4"][name], q["fd3"][name], q["value"][name]
        err = min(_rel(g, f4), _rel(g, f3)) if (f4 or f3) else (0.0 if g == 0 else math.inf)
        print(f"  {name:34s} {g:12.5e} {f4:12.5e} {f3:12.5e} {err:8.1e} {g * x:+11.4f}")
        assert math.isfinite(g), name
        # tiny: |dT/dp * p| (dT/dp where p = 0) below NOT_TINY_S by the gradient and by the
        # differences at 1e-4
        scale = abs(x) if x != 0 else 1.0
        if max(abs(g), abs(f4)) * scale > NOT_TINY_S and err > 0.01:
            failures.append((name, g, f4, f3))
    print("timing [s]:", {k: round(v, 1) for k, v in q["timing"].items()})
    assert not failures, failures


@pytest.mark.slow
def test_qss_gradient_is_zero_for_unused_fields(qss_results):
    g = qss_results["grad"]
    for name in (
        "chassis.yaw_inertia_kgm2",
        "chassis.load_transfer_lag_s",
        "powertrain.downshift_rpm",
        "powertrain.shift_time_s",
        "powertrain.shift_ramp_s",
        "powertrain.rear_wheel_inertia_kgm2",
        "powertrain.engine_inertia_kgm2",
        "steering.max_angle_rad",
        "steering.max_rate_radps",
    ):
        assert g[name] == 0.0, name


@pytest.mark.slow
def test_closed_loop_brake_bias_gradient(closed_loop_results):
    c = closed_loop_results
    print(
        f"\nclosed loop seed_sector: lap {c['lap_s']:.4f} s, dT/dbias = {c['grad']:.4f} s "
        f"(grad, {1e3 * c['grad_s']:.0f} ms after compilation); central differences: "
        + ", ".join(f"{d}: {v:.4f} ({100 * _rel(c['grad'], v):.2f} %)" for d, v in c["fd"].items())
        + f"; timing [s]: {c['timing']}"
    )
    assert math.isfinite(c["grad"]) and c["grad"] < 0.0  # more front bias is faster here
    assert _rel(c["grad"], c["fd"]["1e-05"]) < 0.01
    assert _rel(c["grad"], c["fd"]["0.001"]) < 0.01


@pytest.mark.slow
def test_optimise_setup_example_improves_and_resimulation_confirms(qss_results, child_out):
    e = qss_results["example"]
    print(
        f"\nexample: QSS {e['qss_before_s']:.4f} -> {e['qss_after_s']:.4f} s (predicted gain "
        f"{e['predicted_gain_s']:.4f} s); closed loop {e['closed_loop_before_s']:.4f} -> "
        f"{e['closed_loop_after_s']:.4f} s (gain {e['resimulated_gain_s']:.4f} s)"
    )
    assert e["predicted_gain_s"] > 0.02
    assert e["resimulated_gain_s"] > 0.0
    assert e["resimulated_gain_s"] == pytest.approx(e["predicted_gain_s"], rel=0.25)
    assert os.path.getsize(child_out) > 10_000
    assert len(e["sensitivities"]) == len(sensitivity.parameter_names())


# ----------------------------------------------------------------------------------------------
# In this process (float32): names, bad input
# ----------------------------------------------------------------------------------------------


def test_parameter_names_cover_every_leaf():
    import jax

    names = sensitivity.parameter_names()
    leaves = jax.tree_util.tree_leaves(VehicleParams())
    assert len(names) == sum(int(np.size(x)) for x in leaves) == 68
    assert "powertrain.gear_ratios[6]" in names and "aero.drag_area_m2" in names


def test_with_values_rejects_unphysical_parameters():
    p = sensitivity.with_values(
        VehicleParams(), {"powertrain.gear_ratios[2]": 6.9, "aero.drag_area_m2": 1.0}
    )
    assert float(p.powertrain.gear_ratios[2]) == 6.9 and float(p.aero.drag_area_m2) == 1.0
    with pytest.raises(ValueError, match="balance_front"):
        sensitivity.with_values(VehicleParams(), {"aero.balance_front": 1.2})
    with pytest.raises(ValueError, match="gear_ratios"):
        sensitivity.with_values(VehicleParams(), {"powertrain.gear_ratios[3]": 8.0})
    with pytest.raises(ValueError, match="mass_kg"):
        VehicleParams().replace(**{"chassis.mass_kg": -1.0})
    with pytest.raises(ValueError, match="unknown parameter"):
        sensitivity.with_values(VehicleParams(), {"aero.wing": 1.0})
