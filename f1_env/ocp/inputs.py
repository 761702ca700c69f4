"""The inputs of :func:`f1_env.ocp.min_time_lap`: their checks, and the margins to the
track's edges."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from f1_env.ocp.model import MODELS
from f1_env.physics.params import VehicleParams
from f1_env.track.geometry import Track

# A car has left the track when no part of it touches the track, whose edges are the white
# lines (FIA International Sporting Code, Appendix L, chapter IV, art. 2 b). A 2022 car is
# 2.0 m wide over its wheels and its rear tyres 0.405 m wide: with the inner edge of an
# outer rear tyre on the line, its centre is 1.0 - 0.405 = 0.6 m past it.
TRACK_LIMITS_MARGIN_M = -0.6
WHOLE_CAR_MARGIN_M = 1.0  # half the car's width: the whole car on the road (the default)
EDGE_MARGIN_MIN_M = -1.0  # past this, no part of a 2 m car is left on the track
# The axle model's bound on the rear wheel's slip ratio: twice the tyre's peak (0.10 for both
# cars), where the longitudinal force has fallen to 0.90 of its peak. An optimal lap does
# not run there; an iterate that does is spinning the wheels (docs/quali_car.md, Sochi).
DEFAULT_MAX_SLIP_RATIO = 0.2


def check_inputs(track, params, model, ds_m, edge_margin_m, start_speed_mps):
    if not isinstance(track, Track):
        raise TypeError(f"track must be a f1_env.track.Track, got {type(track).__name__}")
    if not isinstance(params, VehicleParams):
        raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be one of {MODELS}")
    arrays = ("powertrain.engine_rpm", "powertrain.engine_torque_nm", "powertrain.gear_ratios")
    for name, value in params.flat().items():
        if np.ndim(value) != (1 if name in arrays else 0):
            raise ValueError(
                f"params.{name} has shape {np.shape(value)}: min_time_lap takes one "
                "parameter set, not a batch"
            )
    for group in ("chassis", "aero", "tyre", "powertrain", "brakes", "steering"):
        dataclasses.replace(getattr(params, group))  # re-runs the physical-range checks
    if not (isinstance(ds_m, (int, float)) and math.isfinite(ds_m) and 0.2 <= ds_m <= 100.0):
        raise ValueError(f"ds_m = {ds_m!r}: mesh spacing must be in [0.2, 100] m")
    if not (
        isinstance(edge_margin_m, (int, float))
        and math.isfinite(edge_margin_m)
        and edge_margin_m >= EDGE_MARGIN_MIN_M
    ):
        raise ValueError(
            f"edge_margin_m = {edge_margin_m!r}: must be >= {EDGE_MARGIN_MIN_M} m (a car "
            "whose centre is further past an edge has left the track)"
        )
    usable = (
        np.asarray(track.half_width_left_m)
        + np.asarray(track.half_width_right_m)
        - 2.0 * edge_margin_m
    )
    if np.min(usable) <= 0.0:
        i = int(np.argmin(usable))
        raise ValueError(
            f"track {track.name!r} is too narrow for the car at s = {track.s_m[i]:.1f} m: "
            f"{track.half_width_left_m[i] + track.half_width_right_m[i]:.2f} m wide, the car "
            f"needs more than 2 x edge_margin_m = {2 * edge_margin_m:.2f} m"
        )
    if (
        np.asarray(track.half_width_left_m)[0] < edge_margin_m
        or np.asarray(track.half_width_right_m)[0] < edge_margin_m
    ):
        raise ValueError(
            f"track {track.name!r}: the start on the centreline is closer than "
            f"edge_margin_m = {edge_margin_m} m to an edge"
        )
    if start_speed_mps is not None and not (
        isinstance(start_speed_mps, (int, float))
        and math.isfinite(start_speed_mps)
        and 1.0 <= start_speed_mps <= 120.0
    ):
        raise ValueError(
            f"start_speed_mps = {start_speed_mps!r}: must be in [1, 120] m/s "
            "(the OCP needs a rolling start)"
        )
