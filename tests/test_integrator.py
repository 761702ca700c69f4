"""The integrator's step matrix against the exact Jacobian of the linear-tyre car."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.track.data import TrackData


@pytest.mark.parametrize(
    "vx, vy, r, omega_slip, steer, brake, gear",
    [
        (10.0, 0.3, 0.2, 0.05, 0.05, 0.0, 0),
        (45.0, -1.0, 0.4, 0.02, -0.03, 0.0, 3),
        (80.0, 0.5, -0.3, -0.03, 0.01, 0.6, 5),
    ],
)
def test_step_matrix_matches_linear_tyre_jacobian(vx, vy, r, omega_slip, steer, brake, gear):
    params = VehicleParams()
    td = TrackData.from_track(tracks.get("seed_sector"))
    rw = params.powertrain.wheel_radius_m
    x = jnp.array([100.0, 0.5, 0.02, vx, vy, r, vx * (1 + omega_slip) / rw, 2.0])
    g = jnp.int32(gear)
    jac = jax.jacfwd(
        lambda z: dynamics.derivatives(z, steer, 0.0, brake, g, 0.0, params, td, unsaturated=True)
    )(x)
    long, lat = dynamics.step_matrix_blocks(x, steer, brake, g, params)
    il, iy = list(dynamics._LONG), list(dynamics._LAT)
    exact_long = np.asarray(jac)[np.ix_(il, il)]
    exact_lat = np.asarray(jac)[np.ix_(iy, iy)]
    # The stiff entries (diagonals and the wheel/chassis couplings) agree closely; the engine
    # slope is kept only where it is stabilising, hence the looser tolerance on omega-omega.
    np.testing.assert_allclose(np.asarray(lat), exact_lat, rtol=0.05, atol=0.05)
    np.testing.assert_allclose(np.asarray(long)[:, 0], exact_long[:, 0], rtol=0.05, atol=0.5)
    np.testing.assert_allclose(np.asarray(long)[0, 1], exact_long[0, 1], rtol=0.02)
    assert np.asarray(long)[1, 1] <= 0.0
    assert abs(np.asarray(long)[1, 1]) >= 0.5 * abs(exact_long[1, 1])
