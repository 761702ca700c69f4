"""Independent NumPy/SciPy re-derivations of the model (not the package's functions).

Eq. (5) of docs/physics.md and its peak and inverse, the engine map as SciPy's PCHIP, and the
parameter values as plain floats for the closed-form checks.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import brentq, minimize_scalar

from validation.common import _f


def _np_magic_formula(slip, fz_n, mu, b, c, e):
    """Eq. (5) in NumPy: ``mu Fz sin(C atan(B s - E (B s - atan(B s))))``."""
    bs = b * np.asarray(slip, float)
    return mu * fz_n * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))


def _np_peak(b, c, e, upper):
    """Slip [-] or [rad] of the maximum of eq. (5) on (0, upper), found numerically."""
    grid = np.linspace(0.0, upper, 20001)
    i = int(np.argmax(_np_magic_formula(grid, 1.0, 1.0, b, c, e)))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda s: -_np_magic_formula(s, 1.0, 1.0, b, c, e),
        bounds=(lo, hi),
        method="bounded",
        options=dict(xatol=1e-12),
    )
    return float(res.x)


def _np_slip_for(u, b, c, e, peak):
    """Slip on the rising side of eq. (5) where it delivers the fraction ``u`` of its peak."""
    u = min(max(float(u), 0.0), 1.0)
    top = _np_magic_formula(peak, 1.0, 1.0, b, c, e)
    if u >= top:
        return peak
    return brentq(lambda s: _np_magic_formula(s, 1.0, 1.0, b, c, e) - u, 0.0, peak, xtol=1e-14)


def _np_engine(params):
    """The engine map as SciPy's PCHIP (clipped at the ends, as in the seed)."""
    pt = params.powertrain
    rpm = np.asarray(pt.engine_rpm, float)
    trq = np.asarray(pt.engine_torque_nm, float)
    spline = PchipInterpolator(rpm, trq)
    return lambda x: spline(np.clip(x, rpm[0], rpm[-1]))


def _car(params):
    """Plain floats of the parameters the closed-form checks need."""
    ch, ae, ty = params.chassis, params.aero, params.tyre
    return dict(
        m=_f(ch.mass_kg),
        g=_f(ch.gravity_mps2),
        a=_f(ch.cog_to_front_m),
        b=_f(ch.cog_to_rear_m),
        h=_f(ch.cog_height_m),
        rho=_f(ae.air_density_kgpm3),
        cla=_f(ae.downforce_area_m2),
        cda=_f(ae.drag_area_m2),
        beta_f=_f(ae.balance_front),
        mu=_f(ty.mu),
        by=_f(ty.b_lat),
        cy=_f(ty.c_lat),
        ey=_f(ty.e_lat),
    )
