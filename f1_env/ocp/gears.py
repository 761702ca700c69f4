"""The gear schedule along a solution: the environment's gearbox run on its speed-time
profile."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.ocp.model import PHYSICS_HZ, RADAU_C
from f1_env.physics import powertrain as ptm

# Consistent schedules (same_shifts): each shift within this distance along the track.
SHIFT_TOLERANCE_M = 15.0


def gearbox_along(speed_mps, gear0, params, dt):
    """The environment's gearbox run along the speeds at the substep boundaries ``speed_mps``
    (n + 1): its state (gear, from_gear, timer) at the start of each of the n substeps."""
    pt = params.powertrain
    v = jnp.asarray(speed_mps)

    def body(carry, v01):
        return ptm.gearbox_update(*carry, v01[0], v01[1], dt, pt), carry

    g0 = jnp.asarray(gear0, jnp.int32)
    _, box = jax.lax.scan(
        body, (g0, g0, jnp.asarray(0.0, v.dtype)), jnp.stack([v[:-1], v[1:]], axis=1)
    )
    return box


def run_gearbox(time_s, speed_mps, gear0, params):
    """The environment's gearbox at the physics rate along ``speed(time)``: (t, gear, in_shift)
    per substep starting at ``t``, as :func:`f1_env.physics.dynamics.substep` sees them."""
    dt = 1.0 / PHYSICS_HZ
    t = np.arange(0.0, float(time_s[-1]) + dt, dt)
    box = gearbox_along(np.interp(np.append(t, t[-1] + dt), time_s, speed_mps), gear0, params, dt)
    gears, shifting, _ = jax.vmap(lambda *b: ptm.shift_state(*b, dt, params.powertrain))(*box)
    return t, np.asarray(gears), np.asarray(shifting, float)


def gear_schedule(s_nodes, time_nodes, speed_nodes, gear0, params):
    """Gear (0-based) at each collocation point (n_int, 2) and the in-shift fraction (n_int,)."""
    t, gears, shifting = run_gearbox(time_nodes, speed_nodes, gear0, params)
    t_pts = np.stack(
        [np.interp(s_nodes[:-1] + c * np.diff(s_nodes), s_nodes, time_nodes) for c in RADAU_C],
        axis=1,
    )
    idx = np.clip(np.floor(t_pts * PHYSICS_HZ - 1e-9).astype(int), 0, t.size - 1)
    gear_pts = gears[idx]
    cum = np.concatenate([[0.0], np.cumsum(shifting) / PHYSICS_HZ])  # time in shift up to t
    t_cum = np.arange(cum.size) / PHYSICS_HZ
    t0, t1 = time_nodes[:-1], time_nodes[1:]
    frac = (np.interp(t1, t_cum, cum) - np.interp(t0, t_cum, cum)) / np.maximum(t1 - t0, 1e-9)
    return gear_pts.astype(np.int32), np.clip(frac, 0.0, 1.0)


def _shifts(gear_pts):
    """The shifts of a schedule (n_int, 2): (collocation-point index, gear after) of each."""
    g = np.asarray(gear_pts).reshape(-1)
    at = np.flatnonzero(np.diff(g)) + 1
    return at, g[at]


def same_shifts(a, b, s_points, tolerance_m: float = SHIFT_TOLERANCE_M) -> bool:
    """Whether two gear schedules (n_int, 2) make the same shifts, each within
    ``tolerance_m`` of the other's (``s_points``: the collocation points' progress, n_int x 2).

    A lap's shifts fall between collocation points, and the schedule of a solution solved with
    a shift a point later may put it a point or two earlier again: the iteration then cycles
    without ever repeating exactly. Near the top of a gear the engine's power is flat, so an
    upshift that moves by a few metres changes the lap by milliseconds (Spielberg, default car:
    upshifts cycling by 10 m, the lap by 3-7 ms between rounds). Within the tolerance the
    schedule is consistent to the mesh's resolution.
    """
    at_a, to_a = _shifts(a)
    at_b, to_b = _shifts(b)
    if at_a.size != at_b.size or not np.array_equal(to_a, to_b):
        return False
    s = np.asarray(s_points).reshape(-1)
    return bool(np.all(np.abs(s[at_a] - s[at_b]) <= tolerance_m))


# A lap that grazes a shift speed (a top speed at an upshift speed, an apex at a downshift
# speed, an upshift near top speed, where the car gains speed slowly) shifts there or not, or
# metres apart, for a change of its speed smaller than the mesh resolves: within this
# fraction of its speed the schedule is the lap's own (within_shift_speeds). 1 % is 118 rpm
# at the 2022 car's 11 800 rpm upshift. Its upshift to 8th, at 288 km/h, lands where the
# ICE gives 7 % less power, and the car gains 0.1 km/h in 3 m there: a lap that holds 7th
# past the shift speed is faster and implies an upshift 60-100 m sooner, whose lap is slower
# and implies the later one again (Montreal, Nurburgring: 7th held to 0.7 % above it).
SHIFT_SPEED_TOLERANCE = 0.01


def within_shift_speeds(
    gear_pts,
    s_nodes,
    time_nodes,
    speed_nodes,
    gear0,
    params,
    s_points,
    tolerance_m: float = SHIFT_TOLERANCE_M,
    speed_tolerance: float = SHIFT_SPEED_TOLERANCE,
) -> bool:
    """Whether the schedule ``gear_pts`` (n_int, 2) lies, point by point, between the
    schedules of the lap ``(time_nodes, speed_nodes)`` with its speeds ``speed_tolerance``
    lower and higher: no lower than the gearbox's gear on the slower speeds, nor higher than
    its gear on the faster ones, each within ``tolerance_m`` along the track (``s_points``:
    the collocation points' progress, n_int x 2).

    Slower speeds shift up later and down earlier, so the two schedules bracket every
    schedule a lap within ``speed_tolerance`` of this one implies: a shift the lap grazes may
    come and go, or move along a stretch where the speed stays that close to the shift
    speed, and the schedule is still the lap's own to that tolerance. A shift that the lap
    misses by more is not bracketed.
    """
    v = np.asarray(speed_nodes, float)
    slower = gear_schedule(s_nodes, time_nodes, v * (1.0 - speed_tolerance), gear0, params)[0]
    faster = gear_schedule(s_nodes, time_nodes, v * (1.0 + speed_tolerance), gear0, params)[0]
    s = np.asarray(s_points).reshape(-1)
    g = np.asarray(gear_pts).reshape(-1)
    lower, upper = slower.reshape(-1), faster.reshape(-1)
    first = np.searchsorted(s, s - tolerance_m, side="left")
    last = np.searchsorted(s, s + tolerance_m, side="right")
    lowest = np.array([lower[a:b].min() for a, b in zip(first, last)])
    highest = np.array([upper[a:b].max() for a, b in zip(first, last)])
    return bool(np.all((lowest <= g) & (g <= highest)))
