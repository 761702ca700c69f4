"""The 2022 Grand Prix qualifying sessions held on the built-in real circuits: the air, the DRS
zones, the set-up and the pole time (sources in docs/quali_car.md#circuits).

``f1_env.track.builtin.get(name, conditions="2022")`` is the circuit with that day's air density and
DRS zones (:meth:`Conditions.apply`). The pole times are what the 2022 qualifying car's
optimal lap is validated against (``benchmarks/real_circuits.py``), and ``trap_kph`` its top
speed, where the pole lap's speed-trap speed was published; ``comparable`` says whether the
surveyed centreline is the layout raced in 2022 and the session was dry.
"""

from __future__ import annotations

import dataclasses

from f1_env.track import conditions


@dataclasses.dataclass(frozen=True)
class Conditions:
    event: str
    date: str  # of qualifying
    altitude_m: float  # above sea level
    temperature_c: float  # air, during qualifying
    drs_zones: int  # DRS zones in use in qualifying
    setup: str  # "medium" or "low" downforce: the preset to race there
    pole_s: float  # fastest lap of Q3
    comparable: bool  # dry session on the surveyed layout
    note: str = ""
    trap_kph: float | None = None  # the pole lap's speed-trap speed, where published

    @property
    def air_density_kgpm3(self) -> float:
        return conditions.air_density_kgpm3(self.altitude_m, self.temperature_c)

    @property
    def preset(self) -> str:
        """The :meth:`f1_env.VehicleParams.preset` for this circuit's set-up."""
        return "f1_2022_quali_low" if self.setup == "low" else "f1_2022_quali"

    def apply(self, track):
        """``track`` with this session's air density and DRS zones on its longest straights
        (:func:`f1_env.track.conditions.drs_zones_on_straights`)."""
        zones = conditions.drs_zones_on_straights(track, self.drs_zones)
        return track.with_conditions(air_density_kgpm3=self.air_density_kgpm3, drs_zones=zones)


_C = Conditions
CONDITIONS_2022 = {
    "sakhir": _C("Bahrain", "2022-03-19", 7, 19.5, 3, "medium", 90.558, True, trap_kph=316.6),
    "melbourne": _C(
        "Australia", "2022-04-09", 10, 24.0, 3, "medium", 77.868, False,
        "layout reprofiled for 2022 (turns 9-10 chicane removed; 5.278 km, survey 5.290 km)",
    ),
    "catalunya": _C(
        "Spain", "2022-05-21", 109, 34.9, 2, "medium", 78.750, False,
        "turn 10 reprofiled in 2021 (4.675 km, survey 4.644 km)",
    ),
    "montreal": _C(
        "Canada", "2022-06-18", 13, 12.8, 3, "medium", 81.299, False, "wet qualifying"
    ),
    "silverstone": _C(
        "Britain", "2022-07-02", 153, 14.8, 2, "medium", 100.983, False, "wet qualifying"
    ),
    "spielberg": _C("Austria", "2022-07-08", 678, 21.7, 3, "medium", 64.984, True),
    "budapest": _C("Hungary", "2022-07-30", 264, 22.0, 2, "medium", 77.377, True),
    "spa": _C(
        "Belgium", "2022-08-27", 401, 19.0, 2, "low", 103.665, True,
        "fastest Q3 lap (Verstappen); Sainz started from pole after penalties",
    ),
    "zandvoort": _C(
        "Netherlands", "2022-09-03", 6, 26.0, 2, "medium", 70.342, False,
        "rebuilt in 2020 with banked turns 3 and 14 (4.259 km, survey 4.312 km)",
    ),
    "monza": _C("Italy", "2022-09-10", 162, 30.0, 2, "low", 80.161, True),
    "suzuka": _C("Japan", "2022-10-08", 45, 20.2, 1, "medium", 89.304, True),
    "austin": _C(
        "United States", "2022-10-22", 161, 28.9, 2, "medium", 94.356, True, trap_kph=322.1
    ),
    "mexico_city": _C("Mexico City", "2022-10-29", 2227, 24.0, 3, "medium", 77.775, True),
    "sao_paulo": _C(
        "Sao Paulo", "2022-11-11", 785, 19.1, 2, "medium", 71.674, False,
        "mixed conditions: one lap on slicks in Q3 before rain",
    ),
    "yas_marina": _C(
        "Abu Dhabi", "2022-11-19", 3, 28.6, 2, "medium", 83.824, False,
        "reprofiled in 2021 (5.281 km, survey 5.532 km)",
    ),
}  # fmt: skip
"""Built-in circuit name -> its 2022 qualifying."""
