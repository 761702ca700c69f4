"""Helpers shared by the validation experiments: plain floats and the default car."""

from __future__ import annotations

import numpy as np

from f1_env.physics.params import VehicleParams


def _f(x) -> float:
    return float(np.asarray(x))


def _default(params):
    return VehicleParams() if params is None else params
