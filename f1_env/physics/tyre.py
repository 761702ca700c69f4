"""Tyre forces: Pacejka magic formula, eq. (5), and the per-axle friction ellipse, eq. (6)."""

from __future__ import annotations

import jax.numpy as jnp

from f1_env.physics import mathfn


def magic_formula(slip, fz_n, mu, b, c, e):
    """Eq. (5): ``F = D sin(C atan(B s - E (B s - atan(B s))))`` with ``D = mu * Fz`` (``sin``
    and ``atan`` of :mod:`f1_env.physics.mathfn`).

    Args:
      slip: slip ratio [-] (longitudinal) or slip angle [rad] (lateral).
      fz_n: normal load [N], >= 0.
      mu, b, c, e: peak friction and the stiffness, shape and curvature factors.
    Returns:
      Force [N], with the sign of ``slip``.
    """
    bs = b * slip
    return mu * fz_n * mathfn.sin(c * mathfn.atan(bs - e * (bs - mathfn.atan(bs))))


MIN_GRIP_SHARE = 0.1  # floor of peak_mu's load factor: grip never vanishes at absurd loads


def peak_mu(fz_n, tyre, transfer_n=0.0):
    """Peak friction coefficient of an axle at load ``fz_n`` [N]: its two tyres' peak forces
    over ``fz_n``.

    Each tyre follows Pacejka's load sensitivity, ``mu (1 + p_Dy2 dfz)`` with
    ``dfz = (F - F0) / F0`` (``Tyre.load_sensitivity`` = p_Dy2; ``F0`` = half of
    ``Tyre.nominal_load_n``, the axle's nominal load). Cornering moves ``transfer_n`` of load
    from the inner to the outer tyre; with loads ``Fz/2 +- d`` the pair delivers
    ``mu(Fz) Fz + 4 mu p_Dy2 d^2 / Fz0``: less than one tyre at the mean load (docs/physics.md,
    #tyre-load-sensitivity). With ``load_sensitivity = 0`` it is ``mu`` at every load and any
    transfer. The load factor is floored at ``MIN_GRIP_SHARE``.
    """
    p, fz0 = tyre.load_sensitivity, tyre.nominal_load_n
    d = jnp.minimum(jnp.abs(transfer_n), 0.5 * fz_n)  # at most the inner tyre's whole load
    factor = 1.0 + p * (fz_n - fz0) / fz0 + 4.0 * p * d * d / (fz0 * fz_n)
    return tyre.mu * jnp.maximum(factor, MIN_GRIP_SHARE)


def axles_grip_n(fz_front_n, fz_rear_n, tyre):
    """Both axles' peak forces [N] at their loads, without lateral transfer: the radius of a
    point mass's friction circle (the QSS reference's and the optimal lap's point mass)."""
    return peak_mu(fz_front_n, tyre) * fz_front_n + peak_mu(fz_rear_n, tyre) * fz_rear_n


def peak_slip(b, c, e):
    """Slip at which eq. (5) peaks, where ``C atan(phi) = pi/2`` (closed form for E = 0).

    For E != 0 the peak solves ``x - E (x - atan x) = tan(pi / (2 C))`` for ``x = B s``; a few
    Newton steps from the E = 0 value converge.
    """
    target = jnp.tan(jnp.pi / (2.0 * c))
    x = target
    for _ in range(20):
        g = x - e * (x - jnp.arctan(x)) - target
        dg = 1.0 - e * (1.0 - 1.0 / (1.0 + x * x))
        x = x - g / dg
    return x / b


def friction_ellipse(fx_n, fy_n, fz_n, mu):
    """Eq. (6), per axle: scale an (Fx, Fy) pair onto the ellipse when it lies outside.

    Both semi-axes are ``mu * Fz`` (the peak of eq. (5) in either direction), so the cap keeps
    ``hypot(Fx, Fy) <= mu * Fz``. Inside it the pair passes through unchanged.
    """
    limit = mu * fz_n
    demand = jnp.sqrt(fx_n * fx_n + fy_n * fy_n + 1e-12)
    scale = jnp.minimum(1.0, limit / demand)
    return fx_n * scale, fy_n * scale


def linear_tyre(slip, fz_n, mu, b, c, e):
    """The slope of eq. (5) at zero slip, ``B C D``, times the slip: the unsaturated tyre."""
    del e
    return b * c * mu * fz_n * slip
