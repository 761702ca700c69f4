"""Built-in tracks, by name.

Corner rows are ``(s_enter, s_apex_start, s_apex_end, s_exit, R_signed)`` [m] as in the seed's
corner table (docs/physics.md#track-geometry: clothoid in, constant-radius arc, clothoid out;
R > 0 is a left-hander); everything between corners is straight. The synthetic tracks are
12 m wide (half width 6 m each side); the real circuits (below) have their surveyed widths.

``seed_sector`` -- the seed's sector, open, 3 100 m, standing start at s = 0 with 60 m/s:

    ====  ===========  ===============  =====
    row   s [m]        R [m]            kind
    ====  ===========  ===============  =====
    C1    350-600      +150             fast left
    C2a   800-950      +40              chicane in (left)
    C2b   980-1080     -40              chicane out (right)
    C3    1300-1500    -25              hairpin (right)
    C4    1900-2300    +200             sweeper (left; the seed's text calls it a right,
                                        its table -- used here -- has +200)
    ====  ===========  ===============  =====

``gp_circuit`` -- synthetic grand-prix circuit, closed, counter-clockwise, 5 182.06 m. Start line
on the main straight 410 m after the last corner; the main straight is 1 310 m long (410 m before
the line, 900 m after it), enough to reach the car's ~99 m/s top speed.

    ====  ==============  ========  ======  ==========================================
    turn  s [m]           R [m]     turn    kind
    ====  ==============  ========  ======  ==========================================
    T1    900-1035        +60       +91 deg medium left at the end of the main straight
    T2    1255-1300       -40       -36 deg chicane, right
    T3    1330-1375       +40       +36 deg chicane, left (30 m after T2)
    T4    1695-2145       +250      +89 deg fast sweeper, left
    T5    2645-2750       +300      +12 deg fast kink, left (back straight)
    T6    2830-2935       -300      -12 deg fast kink, right
    T7    3485-3578       +20       +181 deg hairpin, left (after a 550 m straight)
    T8    3688-3838       -70       -90 deg medium right
    T9    3898-4138       -350      -29 deg fast sweeper, right (esses)
    T10   4168-4408       +350      +29 deg fast sweeper, left (esses)
    T11   4581.6-4771.6   +89.67    +89 deg medium left onto the main straight
    ====  ==============  ========  ======  ==========================================

``short_circuit`` -- synthetic technical circuit, closed, clockwise, 2 458.99 m; slow and medium
corners only, longest straight 440 m (main straight 355 m: 105 m before the line, 250 after it).

    ====  ==============  ========  ======  ==========================================
    turn  s [m]           R [m]     turn    kind
    ====  ==============  ========  ======  ==========================================
    T1    250-330         -35       -90 deg slow right
    T2    480-540         +50       +46 deg medium left
    T3    620-680         -50       -46 deg medium right
    T4    830-940         -60       -76 deg medium right
    T5    1140-1220       -18       -175 deg hairpin, right
    T6    1340-1430       +25       +149 deg slow left (hairpin-like)
    T7    1870-1970       -45       -89 deg medium right (after the 440 m back straight)
    T8    2253.7-2353.7   -51.20    -78 deg medium right onto the main straight
    ====  ==============  ========  ======  ==========================================

How the closed tables were made: all rows but the last were chosen with round numbers. Then
three numbers were solved (``scipy.optimize.fsolve``, from the analytic heading sum and the
2x2 linear system that the two straight lengths give) so that the centreline turns by exactly
+-2*pi and ends at its start: the last corner's radius, the length of the straight before the
last corner (which moves the last corner, hence its non-round positions) and the final straight
(hence the non-round length). The solved values are hard-coded below at full float precision;
nothing is solved at import. Closure achieved (1 m grid): below 1e-12 m and 1e-15 rad.

Real circuits -- closed, clockwise (Suzuka: a figure of eight), read from the centreline CSVs
of the TUM racetrack-database (github.com/TUMFTM/racetrack-database, LGPL-3.0) shipped
unmodified in ``f1_env/track/circuits/`` (its ``LICENSE`` and ``SOURCE.md``) by
:meth:`Track.from_csv` with its default smoothing (docs/tracks.md#real-circuits):

    ===========  ==========  ===============  =================================
    name         length      official length  source file
    ===========  ==========  ===============  =================================
    monza        5.781 km    5.793 km         ``circuits/Monza.csv``
    spa          6.996 km    7.004 km         ``circuits/Spa.csv``
    silverstone  5.880 km    5.891 km         ``circuits/Silverstone.csv``
    suzuka       5.796 km    5.807 km         ``circuits/Suzuka.csv``
    budapest     4.372 km    4.381 km         ``circuits/Budapest.csv`` (Hungaroring)
    spielberg    4.309 km    4.318 km         ``circuits/Spielberg.csv`` (Red Bull Ring)
    ===========  ==========  ===============  =================================

Suzuka's centreline crosses itself on the bridge; the warning :meth:`Track.from_csv` gives for
that is not repeated for the built-in track.
"""

from __future__ import annotations

import functools
import warnings
from pathlib import Path

from f1_env.track.geometry import Track
from f1_env.track.procedural import random_track  # f1_env.track.builtin.random_track

__all__ = [
    "GP_CIRCUIT_CORNERS",
    "SEED_SECTOR_CORNERS",
    "SHORT_CIRCUIT_CORNERS",
    "all_names",
    "circuit_names",
    "get",
    "is_known",
    "known_text",
    "names",
    "random_track",
]

HALF_WIDTH_M = 6.0
"""Half width [m] of every synthetic built-in track (12 m wide; the real circuits have their
surveyed widths)."""

SEED_SECTOR_CORNERS = (
    # (s_enter, s_apex_start, s_apex_end, s_exit, R_signed) [m]
    (350.0, 430.0, 520.0, 600.0, +150.0),  # C1 fast left
    (800.0, 840.0, 900.0, 950.0, +40.0),  # C2a chicane in
    (980.0, 1010.0, 1040.0, 1080.0, -40.0),  # C2b chicane out
    (1300.0, 1360.0, 1440.0, 1500.0, -25.0),  # C3 hairpin (right)
    (1900.0, 1990.0, 2200.0, 2300.0, +200.0),  # C4 sweeper (left)
)
SEED_SECTOR_LENGTH_M = 3100.0
SEED_SECTOR_START_SPEED_MPS = 60.0

GP_CIRCUIT_CORNERS = (
    (900.0, 940.0, 995.0, 1035.0, 60.0),  # T1 medium left
    (1255.0, 1275.0, 1280.0, 1300.0, -40.0),  # T2 chicane right
    (1330.0, 1350.0, 1355.0, 1375.0, 40.0),  # T3 chicane left
    (1695.0, 1755.0, 2085.0, 2145.0, 250.0),  # T4 fast sweeper left
    (2645.0, 2685.0, 2710.0, 2750.0, 300.0),  # T5 kink left
    (2830.0, 2870.0, 2895.0, 2935.0, -300.0),  # T6 kink right
    (3485.0, 3515.0, 3548.0, 3578.0, 20.0),  # T7 hairpin left
    (3688.0, 3728.0, 3798.0, 3838.0, -70.0),  # T8 medium right
    (3898.0, 3958.0, 4078.0, 4138.0, -350.0),  # T9 sweeper right
    (4168.0, 4228.0, 4348.0, 4408.0, 350.0),  # T10 sweeper left
    (
        4581.611239439376,
        4631.611239439376,
        4721.611239439376,
        4771.611239439376,
        89.66998303008798,
    ),  # T11 medium left (solved)
)
GP_CIRCUIT_LENGTH_M = 5182.064166370379  # solved

SHORT_CIRCUIT_CORNERS = (
    (250.0, 275.0, 305.0, 330.0, -35.0),  # T1 slow right
    (480.0, 500.0, 520.0, 540.0, 50.0),  # T2 medium left
    (620.0, 640.0, 660.0, 680.0, -50.0),  # T3 medium right
    (830.0, 860.0, 910.0, 940.0, -60.0),  # T4 medium right
    (1140.0, 1165.0, 1195.0, 1220.0, -18.0),  # T5 hairpin right
    (1340.0, 1365.0, 1405.0, 1430.0, 25.0),  # T6 slow left
    (1870.0, 1900.0, 1940.0, 1970.0, -45.0),  # T7 medium right
    (
        2253.7200880005385,
        2283.7200880005385,
        2323.7200880005385,
        2353.7200880005385,
        -51.19532709905629,
    ),  # T8 medium right (solved)
)
SHORT_CIRCUIT_LENGTH_M = 2458.9870357103428  # solved


def _seed_sector() -> Track:
    return Track.from_corners(
        SEED_SECTOR_CORNERS,
        SEED_SECTOR_LENGTH_M,
        HALF_WIDTH_M,
        False,
        name="seed_sector",
        start_speed_mps=SEED_SECTOR_START_SPEED_MPS,
    )


def _gp_circuit() -> Track:
    return Track.from_corners(
        GP_CIRCUIT_CORNERS, GP_CIRCUIT_LENGTH_M, HALF_WIDTH_M, True, name="gp_circuit"
    )


def _short_circuit() -> Track:
    return Track.from_corners(
        SHORT_CIRCUIT_CORNERS, SHORT_CIRCUIT_LENGTH_M, HALF_WIDTH_M, True, name="short_circuit"
    )


_CIRCUITS_DIR = Path(__file__).with_name("circuits")
_CIRCUIT_FILES = {  # built-in name: TUM racetrack-database centreline in _CIRCUITS_DIR
    "monza": "Monza.csv",
    "spa": "Spa.csv",
    "silverstone": "Silverstone.csv",
    "suzuka": "Suzuka.csv",
    "budapest": "Budapest.csv",
    "spielberg": "Spielberg.csv",
    # the database's other circuits that have held a Grand Prix since 2000
    "austin": "Austin.csv",
    "catalunya": "Catalunya.csv",
    "hockenheim": "Hockenheim.csv",
    "melbourne": "Melbourne.csv",
    "mexico_city": "MexicoCity.csv",
    "montreal": "Montreal.csv",
    "nuerburgring": "Nuerburgring.csv",
    "sakhir": "Sakhir.csv",
    "sao_paulo": "SaoPaulo.csv",
    "sepang": "Sepang.csv",
    "shanghai": "Shanghai.csv",
    "sochi": "Sochi.csv",
    "yas_marina": "YasMarina.csv",
    "zandvoort": "Zandvoort.csv",
}
# Centrelines whose smoothed edges fold over themselves somewhere (a narrow, tight corner):
# Track.from_csv warns about it; for the built-in tracks the warning is not repeated.
_FOLDING_EDGES = ("sakhir", "shanghai")


def _real_circuit(name: str) -> Track:
    with warnings.catch_warnings():
        if name == "suzuka":  # the figure of eight crosses itself on a bridge
            warnings.filterwarnings("ignore", ".*the centreline crosses itself", UserWarning)
        if name in _FOLDING_EDGES:
            warnings.filterwarnings("ignore", ".*edge folds over itself", UserWarning)
        return Track.from_csv(_CIRCUITS_DIR / _CIRCUIT_FILES[name], name=name)


_SYNTHETIC = {
    "seed_sector": _seed_sector,
    "gp_circuit": _gp_circuit,
    "short_circuit": _short_circuit,
}
_BUILDERS = {
    **_SYNTHETIC,
    **{name: functools.partial(_real_circuit, name) for name in _CIRCUIT_FILES},
}
RANDOM_PREFIX = "random_"  # get("random_<seed>") is random_track(seed)


def names() -> list[str]:
    """Names of the synthetic built-in tracks: the benchmark set every table and validation
    runs on (``seed_sector``, ``gp_circuit``, ``short_circuit``)."""
    return list(_SYNTHETIC)


def circuit_names() -> list[str]:
    """Names of the built-in real circuits (TUM racetrack-database centrelines)."""
    return list(_CIRCUIT_FILES)


def all_names() -> list[str]:
    """Every built-in track: :func:`names` then :func:`circuit_names`."""
    return list(_BUILDERS)


def _random_seed(name) -> int | None:
    if isinstance(name, str) and name.startswith(RANDOM_PREFIX):
        digits = name[len(RANDOM_PREFIX) :]
        if digits.isdigit() and digits.isascii():
            return int(digits)
    return None


def is_known(name) -> bool:
    """Whether :func:`get` knows ``name``: a built-in track or ``"random_<seed>"``."""
    return (isinstance(name, str) and name in _BUILDERS) or _random_seed(name) is not None


def known_text() -> str:
    """The names :func:`get` takes, for error messages."""
    return f"{', '.join(_BUILDERS)}, or {RANDOM_PREFIX}<seed> (a procedural circuit)"


def get(name: str, conditions: str | None = None) -> Track:
    """The built-in track ``name`` (built once, then cached; its arrays are read-only);
    ``"random_<seed>"`` is :func:`random_track` of that seed.

    ``conditions="2022"``: a real circuit with the air density and the DRS zones of its 2022
    qualifying (:data:`f1_env.track.calendar.CONDITIONS_2022`, docs/tracks.md#conditions);
    ``None`` (default): as surveyed, with neither (the car's air density, no DRS).
    """
    if not is_known(name):
        raise ValueError(f"name: unknown track {name!r}; known: {known_text()}")
    if conditions is None:
        return _build(name)
    if conditions != "2022":
        raise ValueError(f"conditions = {conditions!r}: must be None or '2022'")
    from f1_env.track.calendar import CONDITIONS_2022

    if name not in CONDITIONS_2022:
        raise ValueError(
            f"conditions='2022': {name!r} held no 2022 Grand Prix; those that did: "
            f"{', '.join(CONDITIONS_2022)}"
        )
    return _build_2022(name)


@functools.cache
def _build(name: str) -> Track:
    seed = _random_seed(name)
    return random_track(seed) if seed is not None else _BUILDERS[name]()


@functools.cache
def _build_2022(name: str) -> Track:
    from f1_env.track.calendar import CONDITIONS_2022

    return CONDITIONS_2022[name].apply(_build(name))
