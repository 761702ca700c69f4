"""Tracks: geometry (:mod:`.geometry`), lookup arrays for jitted physics (:mod:`.data`), and the
built-in tracks (:mod:`.builtin`, also ``f1_env.tracks``). Imports only :mod:`f1_env.physics`
(and :mod:`f1_env.util`).
"""

from f1_env.track.geometry import (
    CLOSURE_TOL_HEADING_RAD,
    CLOSURE_TOL_POSITION_M,
    CSV_COLUMNS,
    MAX_CSV_COORD_M,
    MAX_CSV_POINTS,
    MIN_CSV_POINTS,
    Track,
)

__all__ = [
    "CLOSURE_TOL_HEADING_RAD",
    "CLOSURE_TOL_POSITION_M",
    "CSV_COLUMNS",
    "MAX_CSV_COORD_M",
    "MAX_CSV_POINTS",
    "MIN_CSV_POINTS",
    "Track",
]
