"""Lap experiments (docs/physics.md#7-a-reference-the-car-can-drive and #integrator).

* :func:`qss_lap_times` -- the QSS reference of the axle model and of the seed's point mass.
* :func:`qss_driver_lap` -- the QSS driver against the QSS reference.
* :func:`convergence` -- the physics step: laps at two physics rates.
* :func:`float64_laps` (:func:`float64_laps_command`, :func:`parse_float64_laps`) -- the float
  precision: the same laps in float64, in a subprocess.
* :func:`friction_use_along_lap` -- eq. (6), the friction ellipse, along a lap.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.envs import rollout, simulate
from f1_env.physics import dynamics
from f1_env.reference import qss
from f1_env.track import builtin as tracks
from validation.common import _default, _f


def qss_lap_times(track_name, params=None):
    """docs/physics.md#7-a-reference-the-car-can-drive: QSS lap time [s] of the axle model and of
    the seed's point mass."""
    params = _default(params)
    track = tracks.get(track_name)
    axle = qss.speed_profile(track, params)
    point = qss.speed_profile(track, params, model="point_mass")
    ta, tp = _f(axle.lap_time_s), _f(point.lap_time_s)
    return dict(
        track=track_name,
        axle_s=ta,
        point_mass_s=tp,
        difference_s=ta - tp,
        max_over_limit_mps=_f(jnp.max(axle.speed_mps - axle.limit_mps)),
    )


def qss_driver_lap(track_name, params=None, *, physics_hz=200.0, control_hz=50.0):
    """The QSS driver (:class:`f1_env.envs.qss_driver.QSSDriver`) on a built-in track: lap time [s],
    the QSS reference, the gap, whether it finished, and the gears it used."""
    from f1_env.envs.qss_driver import QSSDriver

    params = _default(params)
    track = tracks.get(track_name)
    traj = simulate.simulate_lap(
        track, QSSDriver(track, params), params, control_hz=control_hz, physics_hz=physics_hz
    )
    lap = traj.lap_time_s
    return dict(
        track=track_name,
        physics_hz=float(physics_hz),
        completed=bool(traj.completed),
        reason=traj.reason,
        lap_time_s=None if lap is None else float(lap),
        qss_lap_time_s=float(traj.qss_lap_time_s),
        gap=None if lap is None else float(lap / traj.qss_lap_time_s - 1.0),
        gears_used=sorted(int(g) for g in np.unique(traj.gear)),
        max_speed_mps=float(np.max(traj.speed_mps)),
        dtype=str(jnp.asarray(0.0).dtype),
    )


def convergence(track_name, physics_hz=(200.0, 400.0), params=None):
    """Integrator convergence: QSS-driver lap times [s] at two physics rates (same 50 Hz
    control) and their relative difference (``laps``: the two :func:`qss_driver_lap` dicts)."""
    laps = [qss_driver_lap(track_name, params, physics_hz=hz) for hz in physics_hz]
    t0, t1 = laps[0]["lap_time_s"], laps[1]["lap_time_s"]
    rel = None if t0 is None or t1 is None else abs(t1 - t0) / t0
    return dict(
        track=track_name,
        physics_hz=[float(h) for h in physics_hz],
        lap_times_s=[t0, t1],
        relative_difference=rel,
        laps=laps,
    )


_FLOAT64_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[3])
import jax
jax.config.update("jax_enable_x64", True)
from validation.laps import qss_driver_lap
names = json.loads(sys.argv[1])
hz = float(sys.argv[2])
print(json.dumps([qss_driver_lap(n, physics_hz=hz) for n in names]))
"""


def float64_laps_command(track_names, physics_hz=200.0):
    """The command that runs :func:`qss_driver_lap` in float64 in a fresh interpreter (x64
    cannot be switched on safely in a process that has already traced float32 code)."""
    repo_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return [
        sys.executable,
        "-c",
        _FLOAT64_CHILD,
        json.dumps(list(track_names)),
        str(float(physics_hz)),
        repo_root,
    ]


def parse_float64_laps(stdout):
    """The result of :func:`float64_laps_command`: one :func:`qss_driver_lap` dict per track."""
    return json.loads(stdout.strip().splitlines()[-1])


def float64_laps(track_names, physics_hz=200.0, timeout_s=600.0):
    """QSS-driver laps in float64 (a subprocess); compare with :func:`qss_driver_lap` here."""
    env = dict(os.environ, JAX_ENABLE_X64="1")
    proc = subprocess.run(
        float64_laps_command(track_names, physics_hz),
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout_s,
        check=True,
    )
    return parse_float64_laps(proc.stdout)


def friction_use_along_lap(track_name, params=None, *, physics_hz=200.0, control_hz=50.0):
    """Eq. (6) along a QSS-driver lap: per control step, each axle's ``hypot(Fx, Fy)`` against
    ``mu Fz`` from :func:`f1_env.physics.dynamics.outputs` (the forces at the start of the step,
    with the pedals the driver applies in it).

    Returns arrays (one value per step driven) of the front and rear utilisation
    ``hypot(Fx, Fy) / (mu Fz)``, their maxima, the number of steps and whether the lap was
    completed.
    """
    from f1_env.envs import core
    from f1_env.envs.qss_driver import QSSDriver

    params = _default(params)
    track = tracks.get(track_name)
    driver = QSSDriver(track, params)
    env = core.make_params(
        track, params, control_hz=control_hz, physics_hz=physics_hz, profile=driver.profile
    )
    max_steps = rollout.max_steps(env)
    policy = rollout.parameterless(driver.jax_policy)

    @jax.jit
    def run(env):
        start, final, recs = rollout.run(policy, None, jax.random.PRNGKey(0), env, max_steps)
        # Forces at the start of each step, with the pedals applied in it.
        before = jax.tree_util.tree_map(
            lambda x0, xs: jnp.concatenate([x0[None], xs[:-1]]),
            start.vehicle,
            recs["state"].vehicle,
        )

        def forces(vehicle, action):
            _, throttle, brake = core.action_to_controls(action, env)
            out = dynamics.outputs(vehicle, throttle, brake, env.vehicle, env.track)
            return {
                k: out[k]
                for k in (
                    "fx_front_n",
                    "fy_front_n",
                    "fz_front_n",
                    "fx_rear_n",
                    "fy_rear_n",
                    "fz_rear_n",
                )
            }

        out = jax.vmap(forces)(before, recs["action"])
        return final.reason, dict(out, valid=recs["valid"])

    reason, recs = jax.device_get(run(env))
    valid = np.asarray(recs["valid"])
    mu = _f(params.tyre.mu)
    use = {}
    for axle in ("front", "rear"):
        fx, fy, fz = (np.asarray(recs[f"{c}_{axle}_n"], float)[valid] for c in ("fx", "fy", "fz"))
        use[axle] = np.hypot(fx, fy) / (mu * fz)
    return dict(
        track=track_name,
        steps=int(valid.sum()),
        completed=core.REASONS[int(reason)] == "lap_completed",
        front_use=use["front"],
        rear_use=use["rear"],
        max_front_use=float(use["front"].max()),
        max_rear_use=float(use["rear"].max()),
    )
