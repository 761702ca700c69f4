"""The 2022 qualifying car's braking against Brembo's published figures: the hardest braking
zones of the eight validation circuits, as Brembo's Formula 1 previews give them (speed
before and after, distance, time with the brake on, peak deceleration), beside the same zones
of the optimal lap of ``benchmarks/real_circuits.py`` (the same preset, conditions, mesh and
starts; read from the optimal-lap cache, solved where it is missing).

    python benchmarks/braking_zones.py               # the table (~1 min with the laps cached)
    python benchmarks/braking_zones.py --zones sakhir  # every braking zone of one lap
    python benchmarks/braking_zones.py --torque      # QSS laps with the brakes Brembo's peaks imply

``--torque``: the total brake torque at which the preset's peak deceleration at Brembo's
speed before braking is Brembo's peak (the brakes' force plus the drag with the flap shut, at
that circuit's air), per braking with a peak, and the QSS reference of each validation
circuit with the preset's brakes capped at their median (the front-rear split unchanged):
how much of the lap the top of the braking is worth.

A zone of the optimal lap runs from where the brake pedal passes 2 % to where it falls back
below it, and counts when the speed drops by at least 40 km/h in it; its deceleration is
``-dv/dt`` between the mesh's nodes (10 m apart), so its peak is a mean over 10 m. Brembo
names each braking by its turn; the table's zone is that turn's braking zone counted along
the lap from the line (``BREMBO[...].zone``).

Brembo's figures are its engineers' for the weekend, not telemetry of the pole lap: its speeds
before braking are above the pole laps' (Bahrain: 328 km/h against Leclerc's 316.6 km/h trap
158 m before turn 1), and some figures are from the next season's previews of the same cars
(``year``).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

import f1_env.ocp as optimal
from f1_env import VehicleParams
from f1_env.physics import powertrain as ptm
from f1_env.reference import qss
from f1_env.track.calendar import CONDITIONS_2022

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_circuits import VALIDATION_STARTS, validation_car  # noqa: E402

G = 9.81
PEDAL_ON = 0.02  # a zone: brake pedal above this
MIN_DROP_KPH = 40.0  # ... and a speed drop of at least this


@dataclasses.dataclass(frozen=True)
class Braking:
    """One braking as Brembo's preview gives it (``None``: not given; ``pedal_kg``: the
    peak load on the brake pedal)."""

    circuit: str
    turn: str
    zone: int  # the optimal lap's braking zone for it, counted from 1 along the lap
    year: int
    before_kph: float
    after_kph: float
    distance_m: float | None
    time_s: float | None
    decel_g: float | None
    pedal_kg: float | None
    source: str


# Brembo's figures, as republished in the previews cited (Italian motorsport press quoting
# Brembo's circuit guides; 2023 where no 2022 figure of that braking was found).
BREMBO = (
    Braking("sakhir", "1", 1, 2022, 328, 80, 131, 2.95, 4.6, None,
            "fuoritraiettoria.com, GP Bahrain 2022 preview"),
    Braking("spa", "5 (Les Combes)", 2, 2022, 327, 150, 120, 1.98, 4.7, 138,
            "motorstyle.tv, 'Spa-Francorchamps, la F.1 torna a frenare forte', 2022"),
    Braking("mexico_city", "1", 1, 2022, 351, 113, 142, 2.61, 4.5, 138,
            "gazzetta.it, 26 October 2022; motorstyle.tv, 2022"),
    Braking("mexico_city", "4", 2, 2022, 316, 91, 126, 2.59, 4.5, None,
            "gazzetta.it, 26 October 2022"),
    Braking("mexico_city", "12", 6, 2022, 314, 137, None, None, 4.4, None,
            "gazzetta.it, 26 October 2022"),
    Braking("spielberg", "1", 1, 2023, 318, 140, 101, 1.85, 5.5, 177,
            "circusf1.com, GP Austria 2023"),
    Braking("suzuka", "9 (Degner 2)", 2, 2022, 250, 124, None, None, 4.3, 133,
            "gazzetta.it, 6 October 2022"),
    Braking("suzuka", "11 (hairpin)", 3, 2022, 251, 75, None, 2.30, None, None,
            "gazzetta.it, 6 October 2022"),
    Braking("suzuka", "16 (chicane)", 5, 2022, 273, 85, 100, 2.33, 4.7, 139,
            "motorstyle.tv, 'Suzuka, i cento metri piu veloci', 2022"),
    Braking("austin", "1", 1, 2022, 313, 101, 114, 2.31, 4.7, 141,
            "motorstyle.tv, 'Austin, la Formula 1 frena il 20 % in meno della MotoGP', 2022"),
    Braking("budapest", "1", 1, 2022, 321, 95, 118, 2.43, 4.6, 142,
            "motorstyle.tv and gazzetta.it, 27 July 2022"),
    Braking("budapest", "2", 2, 2022, 289, 131, None, None, None, 139,
            "formula1.it, Hungaroring preview, 2022"),
    Braking("budapest", "12", 5, 2022, 285, 125, None, None, None, 143,
            "formula1.it, Hungaroring preview, 2022"),
    Braking("monza", "1", 1, 2023, 334, 89, 122, 2.57, 5.2, 161,
            "motorstyle.tv, 'Monza circuit: 6 frenate ma quattro da urlo', 2023"),
)  # fmt: skip


def braking_zones(lap, pedal_on=PEDAL_ON, min_drop_kph=MIN_DROP_KPH):
    """The braking zones of an optimal lap, in order along it: dicts of ``s_m`` (where the
    pedal goes on), ``before_kph``, ``after_kph`` (the zone's lowest speed), ``distance_m``
    and ``time_s`` with the pedal on, ``decel_g`` (the peak of ``-dv/dt`` between nodes)."""
    s, t, v = np.asarray(lap.s_m), np.asarray(lap.time_s), np.asarray(lap.speed_mps)
    on = np.asarray(lap.brake) > pedal_on
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    zones = []
    for start, stop in zip(edges[::2], edges[1::2]):  # on over nodes [start, stop)
        end = min(stop, s.size - 1)  # the node where it is off again
        seg = slice(start, end + 1)
        drop = (v[start] - v[seg].min()) * 3.6
        if drop < min_drop_kph:
            continue
        decel = -np.diff(v[seg]) / np.diff(t[seg])
        zones.append(
            dict(
                s_m=float(s[start]),
                before_kph=float(v[start] * 3.6),
                after_kph=float(v[seg].min() * 3.6),
                distance_m=float(s[end] - s[start]),
                time_s=float(t[end] - t[start]),
                decel_g=float(decel.max() / G),
            )
        )
    return zones


def implied_torque_nm(b):
    """Total brake torque [N m] whose force, with the drag (flap shut) at ``b.before_kph``,
    gives Brembo's peak deceleration ``b.decel_g`` to the preset of ``b.circuit``."""
    cond = CONDITIONS_2022[b.circuit]
    _, params = validation_car(b.circuit)
    v = b.before_kph / 3.6
    drag = 0.5 * cond.air_density_kgpm3 * params.aero.drag_area_m2 * v * v
    force = params.chassis.mass_kg * G * b.decel_g - drag
    return force * params.powertrain.wheel_radius_m


def torque_table():
    torques = [implied_torque_nm(b) for b in BREMBO if b.decel_g is not None]
    per_kg = [implied_torque_nm(b) / b.pedal_kg for b in BREMBO if b.decel_g and b.pedal_kg]
    cap = float(np.median(torques))
    lines = [
        f"Brake torque at Brembo's peaks: {min(torques) / 1e3:.1f}-{max(torques) / 1e3:.1f} kN m "
        f"over {len(torques)} brakings, median {cap / 1e3:.1f} kN m (the preset's full pedal: "
        f"{float(ptm.max_brake_torque_nm(VehicleParams.preset('f1_2022_quali').brakes)) / 1e3:.1f}"
        f" kN m); per kg of Brembo's pedal load {min(per_kg) / 1e3:.3f}-{max(per_kg) / 1e3:.3f}"
        f" kN m over the {len(per_kg)} with one.",
        "",
        "| circuit | QSS reference | brakes capped at the median | change |",
        "|---|---:|---:|---:|",
    ]
    for name in sorted({b.circuit for b in BREMBO}, key=[b.circuit for b in BREMBO].index):
        track, params = validation_car(name)
        bias = params.brakes.bias_front
        capped = params.replace(
            **{
                "brakes.peak_torque_front_nm": bias * cap,
                "brakes.peak_torque_rear_nm": (1.0 - bias) * cap,
            }
        )
        t0 = float(qss.speed_profile(track, params).lap_time_s)
        t1 = float(qss.speed_profile(track, capped).lap_time_s)
        lines.append(f"| {name} | {t0:.3f} s | {t1:.3f} s | {100 * (t1 / t0 - 1):+.2f} % |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def _lap(name, starts):
    return optimal.min_time_lap(*validation_car(name), starts=starts)


def _cell(x, digits=0, unit=""):
    return "-" if x is None else f"{x:.{digits}f}{unit}"


def table(starts=VALIDATION_STARTS):
    head = (
        "| circuit | turn | Brembo: before -> after | distance | time | peak | "
        "optimal lap: before -> after | distance | time | peak |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    )
    lines, ratios = [head], []
    laps = {}
    for b in BREMBO:
        if b.circuit not in laps:
            laps[b.circuit] = braking_zones(_lap(b.circuit, starts))
        z = laps[b.circuit][b.zone - 1]
        year = "" if b.year == 2022 else f" ({b.year})"
        lines.append(
            f"| {b.circuit} | {b.turn}{year} | {b.before_kph:.0f} -> {b.after_kph:.0f} km/h | "
            f"{_cell(b.distance_m, 0, ' m')} | {_cell(b.time_s, 2, ' s')} | "
            f"{_cell(b.decel_g, 1, ' g')} | "
            f"{z['before_kph']:.0f} -> {z['after_kph']:.0f} km/h | {z['distance_m']:.0f} m | "
            f"{z['time_s']:.2f} s | {z['decel_g']:.1f} g |"
        )
        if b.time_s is not None:
            ratios.append(_compare(b, z))
        print(lines[-1], flush=True)
    rate = [r["rate"] for r in ratios]
    peak = [r["peak"] for r in ratios if r["peak"] is not None]
    cost = sum(r["cost_s"] for r in ratios)
    lines.append(
        f"\nOver the {len(ratios)} zones with a time, the optimal lap's mean deceleration "
        f"(speed drop / time) is {np.mean(rate):.2f} times Brembo's "
        f"({min(rate):.2f}-{max(rate):.2f}), its peak {np.mean(peak):.2f} times "
        f"({min(peak):.2f}-{max(peak):.2f}). Braking through its own speed drops at Brembo's "
        f"mean rates would cost it {cost:.2f} s over these zones "
        f"({cost / len(ratios):.2f} s a zone; constant deceleration, the same speed before)."
    )
    return "\n".join(lines)


def _compare(b, z):
    """The optimal lap's zone ``z`` against Brembo's braking ``b``: the ratio of their mean
    decelerations (speed drop / time), of their peaks, and the time the lap would lose
    braking through its own speed drop at Brembo's mean rate: at a constant deceleration
    from the same speed before, a zone that takes ``dt`` longer starts ``dt (v0 + v1) / 2``
    sooner, which at ``v0`` the car would have covered in ``dt (v0 + v1) / (2 v0)``, so it
    loses ``dt (v0 - v1) / (2 v0)``."""
    drop_b = (b.before_kph - b.after_kph) / 3.6
    drop_z = (z["before_kph"] - z["after_kph"]) / 3.6
    rate_b, rate_z = drop_b / b.time_s, drop_z / z["time_s"]
    dt = drop_z / rate_b - z["time_s"]
    v0 = z["before_kph"] / 3.6
    return dict(
        rate=rate_z / rate_b,
        peak=None if b.decel_g is None else z["decel_g"] / b.decel_g,
        cost_s=dt * drop_z / (2.0 * v0),
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--zones", metavar="CIRCUIT", help="print every braking zone of one lap")
    p.add_argument(
        "--torque", action="store_true", help="QSS laps with the brakes Brembo's peaks imply"
    )
    p.add_argument(
        "--starts",
        type=int,
        default=VALIDATION_STARTS,
        metavar="N",
        help=f"the optimal laps' starts, as in real_circuits.py (default {VALIDATION_STARTS})",
    )
    a = p.parse_args(argv)
    if a.starts < 1:
        p.error(f"--starts {a.starts}: must be >= 1")
    if a.torque:
        print(torque_table())
        return 0
    if a.zones is not None:
        if a.zones not in CONDITIONS_2022:
            p.error(f"--zones {a.zones!r}: not a 2022 circuit ({sorted(CONDITIONS_2022)})")
        for k, z in enumerate(braking_zones(_lap(a.zones, a.starts)), 1):
            print(
                f"{k}: s {z['s_m']:.0f} m, {z['before_kph']:.0f} -> {z['after_kph']:.0f} km/h "
                f"in {z['distance_m']:.0f} m, {z['time_s']:.2f} s, peak {z['decel_g']:.2f} g"
            )
        return 0
    print(table(a.starts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
