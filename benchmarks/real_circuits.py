"""Real circuits: the 2022 qualifying car's optimal lap against the 2022 pole, and the optimal
lap's convergence on every built-in real circuit.

    python benchmarks/real_circuits.py                # validation table, 8 circuits (~20 min cold)
    python benchmarks/real_circuits.py --all          # + every circuit, 2022 car and default car
    python benchmarks/real_circuits.py --track monza  # one circuit
    python benchmarks/real_circuits.py --no-cache     # solve again
    python benchmarks/real_circuits.py --tyres        # QSS reference, load-sensitive tyres
    python benchmarks/real_circuits.py --edge-margin -0.6  # the track-limits rule's width
    python benchmarks/real_circuits.py --track sochi --max-slip-ratio inf  # no slip bound
    python benchmarks/real_circuits.py --starts 1     # one start per optimal lap
    python benchmarks/real_circuits.py --extra-mass 10  # the preset 10 kg heavier
    python benchmarks/real_circuits.py --track spielberg --track-limits 3600:4150  # turns 9-10

**Validation** (default): on each 2022 circuit whose surveyed layout is the one raced and whose
qualifying was dry (``f1_env.track.calendar``, ``comparable``), the preset of its set-up
(``VehicleParams.preset("f1_2022_quali")``, low downforce at Monza and Spa) on the circuit
with that day's air and DRS zones (``tracks.get(name, conditions="2022")``): the optimal lap
(:func:`f1_env.ocp.min_time_lap` on its default mesh, 10 m on a surveyed track, the whole car
on the road), the QSS reference on the centreline and the QSS driver tracking it, each against
the pole. The layout notes of the circuits left out are printed below the table.
Each optimal lap is the fastest of ``--starts`` solves of its finest mesh (default
``VALIDATION_STARTS``, 3; ``min_time_lap``'s ``starts``): a min-time lap has local optima,
and one start can end in a slower line through a corner (the table's "starts" column gives
each start's lap).
``--edge-margin M`` solves the optimal laps with the car's centre ``M`` metres inside the
surveyed edges instead (negative: past them; ``-0.6`` is the track-limits rule's, a car with
one tyre on the line, :data:`f1_env.ocp.solve.TRACK_LIMITS_MARGIN_M`).
``--extra-mass KG`` solves them with the preset ``KG`` kilograms heavier (its inertia
unchanged): the 2022 cars ran above the rules' minimum mass that the preset takes
(docs/quali_car.md, "The pole cars' mass").
``--track-limits S0:S1`` (with one ``--track``; repeatable) lets the car run with one tyre on
the surveyed edge between s = ``S0`` and ``S1`` m of the centreline (its centre
``TRACK_LIMITS_MARGIN_M`` past the edge), and keeps the margin in use elsewhere
(docs/quali_car.md, "Spielberg's turns 9 and 10").

**Tyres** (``--tyres``): the QSS reference of the preset with the load-sensitive tyres of the
sources in docs/quali_car.md (``Tyre.load_sensitivity``) instead of its one friction value.

**Convergence** (``--all``): the optimal lap of the 2022 car (2022 conditions where the circuit
held a 2022 race) and of the default car (no conditions) on every built-in real circuit: IPOPT's
status, whether the gear schedule is consistent, the solve time.

Prints Markdown tables (the README's) and, with ``--out``, writes them and a JSON record.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import f1_env.ocp as optimal
from f1_env import VehicleParams
from f1_env.envs.qss_driver import QSSDriver
from f1_env.envs.simulate import simulate_lap
from f1_env.ocp.gears import SHIFT_SPEED_TOLERANCE
from f1_env.reference import qss
from f1_env.track import builtin as tracks
from f1_env.track.calendar import CONDITIONS_2022

# The validation's optimal laps: the fastest of this many starts each (min_time_lap's starts).
VALIDATION_STARTS = 3


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--all", action="store_true", help="also the convergence table, every circuit")
    p.add_argument("--track", action="append", default=[], help="circuit(s) (default: the 8)")
    p.add_argument("--no-cache", action="store_true", help="solve again, do not read the cache")
    p.add_argument("--no-driver", action="store_true", help="skip the QSS driver's laps")
    p.add_argument("--out", type=Path, default=None, help="write tables and JSON here")
    p.add_argument(
        "--tyres",
        action="store_true",
        help="only the QSS reference with load-sensitive tyres of the sources (~2 min)",
    )
    p.add_argument(
        "--edge-margin",
        type=float,
        default=None,
        metavar="M",
        help="optimal laps with the car's centre M m inside the edges (default: half its width)",
    )
    p.add_argument(
        "--max-slip-ratio",
        type=float,
        default=None,
        metavar="K",
        help="optimal laps with the rear wheel's slip ratio bounded by K, 'inf' for no bound "
        "(default: ocp.min_time_lap's, ocp.solve.DEFAULT_MAX_SLIP_RATIO)",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=VALIDATION_STARTS,
        metavar="N",
        help=f"validation: each optimal lap the fastest of N starts (default {VALIDATION_STARTS})",
    )
    p.add_argument(
        "--extra-mass",
        type=float,
        default=0.0,
        metavar="KG",
        help="validation: the preset this many kg heavier (default 0)",
    )
    p.add_argument(
        "--track-limits",
        action="append",
        default=[],
        metavar="S0:S1",
        help="validation, one --track: between s = S0 and S1 m the car may run with one tyre "
        "on the edge (its centre ocp.solve.TRACK_LIMITS_MARGIN_M past it)",
    )
    a = p.parse_args(argv)
    if not (math.isfinite(a.extra_mass) and -50.0 <= a.extra_mass <= 200.0):
        p.error(f"--extra-mass {a.extra_mass}: must be a mass in kg within [-50, 200]")
    if a.starts < 1:
        p.error(f"--starts {a.starts}: must be >= 1")
    if a.max_slip_ratio is not None and not (
        0.0 < a.max_slip_ratio <= 1.0 or a.max_slip_ratio == math.inf
    ):
        p.error(f"--max-slip-ratio {a.max_slip_ratio}: must be in (0, 1], or inf (no bound)")
    for name in a.track:
        if name not in tracks.circuit_names():
            p.error(f"--track {name!r}: not a built-in real circuit ({tracks.circuit_names()})")
    limits = _track_limit_ranges(p, a)
    cache = not a.no_cache
    chosen = a.track or [n for n, c in CONDITIONS_2022.items() if c.comparable]
    if a.tyres:
        print(_tyre_table([n for n in chosen if n in CONDITIONS_2022]))
        return 0
    rows = [
        _validation_row(
            n,
            cache,
            not a.no_driver,
            a.edge_margin,
            a.max_slip_ratio,
            a.starts,
            a.extra_mass,
            limits,
        )
        for n in chosen
        if n in CONDITIONS_2022
    ]
    text = [_validation_table(rows), _left_out()]
    record = {"validation": rows}
    if a.all or (a.track and any(n not in CONDITIONS_2022 for n in a.track)):
        names = a.track or tracks.circuit_names()
        conv = [
            _convergence_row(n, car, cache, a.max_slip_ratio)
            for n in names
            for car in ("2022", "default")
        ]
        text.append(_convergence_table(conv))
        record["convergence"] = conv
    print("\n\n".join(text))
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "real_circuits.md").write_text("\n\n".join(text) + "\n")
        (a.out / "real_circuits.json").write_text(json.dumps(record, indent=1))
    failed = [r for r in rows + record.get("convergence", []) if not r["converged"]]
    return 1 if failed else 0


def _track_limit_ranges(p, a):
    """The ``--track-limits`` ranges ``[(s0, s1), ...]`` [m], checked against the one
    ``--track`` they belong to (``p.error`` names a bad one)."""
    if not a.track_limits:
        return []
    if len(a.track) != 1 or a.track[0] not in CONDITIONS_2022:
        p.error("--track-limits: give exactly one --track, a 2022 circuit (the ranges are its s)")
    length = tracks.get(a.track[0]).length_m
    ranges = []
    for text in a.track_limits:
        try:
            s0, s1 = (float(x) for x in text.split(":"))
        except ValueError:
            p.error(f"--track-limits {text!r}: expected S0:S1, two distances in m")
        if not (0.0 <= s0 < s1 <= length):
            p.error(f"--track-limits {text!r}: need 0 <= S0 < S1 <= {length:.1f} m")
        ranges.append((s0, s1))
    if a.edge_margin is not None and a.edge_margin < optimal.solve.TRACK_LIMITS_MARGIN_M:
        p.error(
            f"--track-limits with --edge-margin {a.edge_margin}: the margin is already past the "
            f"track limits' {optimal.solve.TRACK_LIMITS_MARGIN_M} m"
        )
    return ranges


def with_track_limits(track, ranges, edge_margin_m=None):
    """``track`` with both edges moved out in each ``(s0, s1)`` of ``ranges`` [m], so that a
    lap solved with ``edge_margin_m`` (default ``min_time_lap``'s, the whole car on the road)
    may run there with its centre ``TRACK_LIMITS_MARGIN_M`` past the surveyed edges: one tyre
    on the line. Elsewhere the track is unchanged."""
    margin = optimal.solve.WHOLE_CAR_MARGIN_M if edge_margin_m is None else edge_margin_m
    widen = np.zeros_like(track.s_m)
    for s0, s1 in ranges:
        widen[(track.s_m >= s0) & (track.s_m <= s1)] = margin - optimal.solve.TRACK_LIMITS_MARGIN_M
    return track.with_half_widths(track.half_width_left_m + widen, track.half_width_right_m + widen)


def _solve(track, params, cache, edge_margin_m=None, max_slip_ratio=None, starts=1):
    t0 = time.perf_counter()
    margin = {} if edge_margin_m is None else dict(edge_margin_m=edge_margin_m)
    lap = optimal.min_time_lap(
        track, params, cache=cache, max_slip_ratio=max_slip_ratio, starts=starts, **margin
    )
    return lap, time.perf_counter() - t0


def validation_car(name, extra_mass_kg=0.0):
    """The validation's track and car on the 2022 circuit ``name``: the circuit with that
    day's air and DRS zones, the preset of its set-up (``extra_mass_kg`` heavier)."""
    cond = CONDITIONS_2022[name]
    params = VehicleParams.preset(cond.preset)
    if extra_mass_kg:
        params = params.replace(**{"chassis.mass_kg": params.chassis.mass_kg + extra_mass_kg})
    return tracks.get(name, conditions="2022"), params


def _validation_row(
    name,
    cache,
    driver,
    edge_margin_m=None,
    max_slip_ratio=None,
    starts=1,
    extra_mass_kg=0.0,
    track_limits=(),
):
    cond = CONDITIONS_2022[name]
    track, params = validation_car(name, extra_mass_kg)
    if track_limits:
        track = with_track_limits(track, track_limits, edge_margin_m)
    lap, wall = _solve(track, params, cache, edge_margin_m, max_slip_ratio, starts)
    ref = float(qss.speed_profile(track, params).lap_time_s)
    drv = None
    if driver:
        run = simulate_lap(track, QSSDriver(track, params), params)
        drv = float(run.lap_time_s) if run.completed else None
    row = dict(
        circuit=name,
        event=cond.event,
        setup=cond.setup,
        air_density_kgpm3=round(cond.air_density_kgpm3, 4),
        drs_zones=[[round(a, 1), round(b, 1)] for a, b in track.drs_zones],
        pole_s=cond.pole_s,
        pole_trap_kph=cond.trap_kph,
        mass_kg=round(float(params.chassis.mass_kg), 3),
        extra_mass_kg=extra_mass_kg,
        optimal_s=lap.lap_time_s,
        edge_margin_m=lap.options["edge_margin_m"],
        track_limits_m=[list(r) for r in track_limits],
        qss_reference_s=ref,
        qss_driver_s=drv,
        **_solve_fields(lap, wall),
    )
    print(_validation_line(row), flush=True)
    return row


def _solve_fields(lap, wall):
    return dict(
        converged=bool(lap.converged),
        status=lap.status,
        gear_schedule_consistent=bool(lap.options.get("gear_schedule_consistent", False)),
        gear_shift_speed_grazed=bool(lap.options.get("gear_shift_speed_grazed", False)),
        iterations=int(lap.iterations),
        solve_time_s=round(float(lap.solve_time_s), 1),
        wall_s=round(wall, 1),
        mguk_energy_mj=(
            None
            if lap.options.get("mguk_energy_j") is None
            else round(lap.options["mguk_energy_j"] * 1e-6, 3)
        ),
        top_speed_kph=round(float(np.max(lap.speed_mps)) * 3.6, 1),
        start_laps_s=lap.options.get("start_laps_s"),
    )


def _gap(x, pole):
    return None if x is None else 100.0 * (x - pole) / pole


def _fmt(x, digits=3):
    return (
        "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"
    )


def _pct(x):
    return "-" if x is None else f"{x:+.2f} %"


def _validation_line(r):
    gap = _pct(_gap(r["optimal_s"], r["pole_s"]))
    return (
        f"{r['circuit']}: optimal {_fmt(r['optimal_s'])} s ({gap} vs pole {r['pole_s']:.3f}), "
        f"{r['status']}, consistent gears "
        f"{r['gear_schedule_consistent']}, {r['solve_time_s']} s solve"
    )


def _gears(row):
    """Whether the gear schedule is the lap's own: to the tolerance along the track, or only
    within ``SHIFT_SPEED_TOLERANCE`` of the lap's speeds where it grazes a shift speed."""
    if not row["gear_schedule_consistent"]:
        return "no"
    if not row["gear_shift_speed_grazed"]:
        return "yes"
    return f"yes, within {100 * SHIFT_SPEED_TOLERANCE:.1f} % of a shift speed"


def _starts(row):
    """Each start's lap [s] (``-``: not converged with a consistent schedule), or ``1``."""
    laps = row.get("start_laps_s")
    if not laps:
        return "1"
    return ", ".join("-" if t is None else f"{t:.3f}" for t in laps)


def _validation_table(rows):
    head = (
        "| circuit (2022 GP) | set-up | air [kg/m^3] | pole 2022 | optimal lap | gap | "
        "QSS reference | gap | QSS driver | gap | top speed | pole's trap | MGU-K energy | "
        "IPOPT | consistent gears | solve | starts |\n"
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|---|"
    )
    lines = [head]
    for r in rows:
        p = r["pole_s"]
        lines.append(
            f"| {r['circuit']} ({r['event']}) | {r['setup']} | {r['air_density_kgpm3']:.3f} | "
            f"{p:.3f} s | {_fmt(r['optimal_s'])} s | {_pct(_gap(r['optimal_s'], p))} | "
            f"{_fmt(r['qss_reference_s'])} s | {_pct(_gap(r['qss_reference_s'], p))} | "
            f"{_fmt(r['qss_driver_s'])} s | {_pct(_gap(r['qss_driver_s'], p))} | "
            f"{r['top_speed_kph']:.0f} km/h | {_fmt(r['pole_trap_kph'], 1)}"
            f"{'' if r['pole_trap_kph'] is None else ' km/h'} | "
            f"{_fmt(r['mguk_energy_mj'], 2)} MJ | {r['status']} | {_gears(r)} | "
            f"{r['solve_time_s']:.0f} s | {_starts(r)} |"
        )
    gaps = [abs(_gap(r["optimal_s"], r["pole_s"])) for r in rows if r["optimal_s"] is not None]
    if gaps:
        lines.append(
            f"\nOptimal lap within 2 % of the pole on {sum(g <= 2.0 for g in gaps)} of "
            f"{len(rows)} circuits, within 4 % on {sum(g <= 4.0 for g in gaps)}; "
            f"mean |gap| {np.mean(gaps):.2f} %."
        )
    if rows and rows[0]["extra_mass_kg"]:  # one extra mass for every row
        lines.append(f"The preset {rows[0]['extra_mass_kg']:+g} kg: {rows[0]['mass_kg']:g} kg.")
    for m in sorted({r["edge_margin_m"] for r in rows}):
        where = f"keeps {m:g} m inside" if m >= 0 else f"may go {-m:g} m past"
        lines.append(f"The optimal laps' car centre {where} the surveyed edges.")
    for r in rows:
        if r.get("track_limits_m"):
            spans = ", ".join(f"{a:g}-{b:g} m" for a, b in r["track_limits_m"])
            lines.append(
                f"{r['circuit']}: one tyre on the surveyed edge allowed at s = {spans} "
                f"(centre {-optimal.solve.TRACK_LIMITS_MARGIN_M:g} m past it), elsewhere as above."
            )
    return "\n".join(lines)


def _per_tyre_line(mu_1, load_1_n, mu_2, load_2_n, nominal_n=4000.0):
    """Tyre fields for one tyre's peak friction falling linearly from ``mu_1`` at ``load_1_n``
    to ``mu_2`` at ``load_2_n``: ``mu`` at ``nominal_n`` per tyre, Pacejka's p_Dy2 there, and
    the axle's nominal load (two tyres)."""
    slope = (mu_2 - mu_1) / (load_2_n - load_1_n)
    mu = mu_1 + slope * (nominal_n - load_1_n)
    return dict(mu=mu, load_sensitivity=slope * nominal_n / mu, nominal_load_n=2.0 * nominal_n)


# Load-sensitive tyres of the sources in docs/quali_car.md#tyres (per tyre, lateral).
TYRES = {
    "constant mu 1.8 (the preset)": None,
    "mu 1.8 at 4 kN, p_Dy2 -0.15 (median slope)": dict(
        mu=1.8, load_sensitivity=-0.15, nominal_load_n=8000.0
    ),
    "Perantoni & Limebeer 2014: 1.80 at 2 kN, 1.45 at 6 kN": _per_tyre_line(1.80, 2e3, 1.45, 6e3),
    "fastest-lap, Melbourne 2022 fit: 2.19 at 2 kN, 1.59 at 8 kN": _per_tyre_line(
        2.19, 2e3, 1.59, 8e3
    ),
}


def _tyre_table(names):
    """The QSS reference of the preset on each circuit with each tyre of ``TYRES`` (the
    lateral load transfer over the preset's 1.6 m track, half of it on each axle)."""
    labels = list(TYRES)
    lines = [
        "| circuit | pole | " + " | ".join(labels) + " |",
        "|---|---:|" + "---:|" * len(labels),
    ]
    for name in names:
        cond = CONDITIONS_2022[name]
        track, base = validation_car(name)
        cells = []
        for label in labels:
            fields = TYRES[label]
            params = (
                base
                if fields is None
                else base.replace(**{f"tyre.{k}": v for k, v in fields.items()})
            )
            t = float(qss.speed_profile(track, params).lap_time_s)
            cells.append(f"{t:.3f} s ({_pct(_gap(t, cond.pole_s))})")
        lines.append(f"| {name} | {cond.pole_s:.3f} s | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    return "\n".join(lines)


def _left_out():
    lines = ["2022 circuits left out of the validation:"]
    for name, c in CONDITIONS_2022.items():
        if not c.comparable:
            lines.append(f"- {name} ({c.event}, pole {c.pole_s:.3f} s): {c.note}")
    return "\n".join(lines)


def _convergence_row(name, car, cache, max_slip_ratio=None):
    if car == "2022":
        cond = CONDITIONS_2022.get(name)
        params = VehicleParams.preset(cond.preset if cond else "f1_2022_quali")
        track = tracks.get(name, conditions="2022") if cond else tracks.get(name)
    else:
        params, track = VehicleParams(), tracks.get(name)
    lap, wall = _solve(track, params, cache, max_slip_ratio=max_slip_ratio)
    row = dict(circuit=name, car=car, lap_s=lap.lap_time_s, **_solve_fields(lap, wall))
    print(
        f"{name} ({car} car): {_fmt(row['lap_s'])} s, {row['status']}, consistent gears "
        f"{row['gear_schedule_consistent']}, {row['solve_time_s']} s solve",
        flush=True,
    )
    return row


def _convergence_table(rows):
    lines = [
        "| circuit | car | optimal lap | IPOPT | gear schedule consistent | iterations | solve |",
        "|---|---|---:|---|---|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['circuit']} | {r['car']} | {_fmt(r['lap_s'])} s | {r['status']} | "
            f"{'yes' if r['gear_schedule_consistent'] else 'no'} | {r['iterations']} | "
            f"{r['solve_time_s']:.0f} s |"
        )
    slowest = max(rows, key=lambda r: r["solve_time_s"])
    lines.append(
        f"\n{sum(r['converged'] for r in rows)} of {len(rows)} solves converged, "
        f"{sum(r['gear_schedule_consistent'] for r in rows)} with a consistent gear schedule; "
        f"slowest {slowest['solve_time_s']:.0f} s ({slowest['circuit']}, {slowest['car']} car)."
    )
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
