"""Physics validation report: every number of the validation experiments, as tables.

    python benchmarks/physics_report.py

Runs :mod:`validation` (seed checks, tyre, constant radius, top speed, standing start,
QSS and QSS-driver laps, integrator convergence, float32 against float64) and prints the
results. The float64 laps run in a subprocess started first, so they overlap the rest.
Takes a few minutes on two CPU cores.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository's validation/

from f1_env.track import builtin as tracks
from validation.cornering import constant_radius_limits
from validation.laps import (
    convergence,
    float64_laps_command,
    friction_use_along_lap,
    parse_float64_laps,
    qss_lap_times,
)
from validation.spot_checks import (
    coast_down,
    kinematic_steer_deg,
    peak_power,
    powertrain_point,
    tyre_peaks,
)
from validation.straight_line import standing_start, top_speed_run


def _rule(title):
    print(f"\n## {title}\n")


def _table(header, rows):
    cells = [header] + [[str(c) for c in r] for r in rows]
    width = [max(len(r[i]) for r in cells) for i in range(len(header))]
    fmt = lambda r: "  ".join(
        c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, width))
    )
    print(fmt(header))
    print("  ".join("-" * w for w in width))
    for r in cells[1:]:
        print(fmt(r))


def main():
    t_start = time.time()
    names = tracks.names()
    float64 = subprocess.Popen(
        float64_laps_command(names),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, JAX_ENABLE_X64="1"),
    )

    _rule("Seed checks (docs/physics.md#checks)")
    cd = coast_down()
    pp = powertrain_point()
    pk = peak_power()
    _table(
        ["check", "model", "reference (independent)", "seed"],
        [
            [
                "coast-down at 50 m/s [m/s^2]",
                f"{cd['ax_mps2']:.4f}",
                f"{cd['drag_prediction_mps2']:.4f} (drag)",
                "-2.029",
            ],
            [
                "engine speed, 120 rad/s in 3rd [rpm]",
                f"{pp['engine_rpm']:.1f}",
                f"{pp['engine_rpm_reference']:.1f}",
                "8021",
            ],
            [
                "wheel torque, 120 rad/s in 3rd [N m]",
                f"{pp['wheel_torque_nm']:.1f}",
                f"{pp['wheel_torque_nm_reference']:.1f} (SciPy PCHIP)",
                "3425",
            ],
            ["peak power [kW]", f"{pk['peak_kw']:.2f}", f"{pk['peak_kw_reference']:.2f}", "722"],
            [
                "  at [rpm]",
                f"{pk['peak_rpm']:.0f}",
                f"{pk['peak_rpm_reference']:.0f}",
                "13139 (400-pt grid)",
            ],
            [
                "kinematic steer, R = 25 m [deg]",
                f"{kinematic_steer_deg(25.0):.3f}",
                "atan(L/R)",
                "7.41",
            ],
        ],
    )

    _rule("Tyre, eq. (5) (docs/physics.md#tyres; peaks found on a grid, Fz = 5 kN)")
    ty = tyre_peaks()
    _table(
        ["curve", "peak at", "peak force [N]", "mu Fz [N]", "far slip [N]"],
        [
            [
                "lateral",
                f"{ty['lateral_peak_deg']:.3f} deg",
                f"{ty['lateral_peak_n']:.2f}",
                f"{ty['mu_fz_n']:.0f}",
                f"{ty['lateral_at_20deg_n']:.0f} at 20 deg",
            ],
            [
                "longitudinal",
                f"{ty['longitudinal_peak']:.4f}",
                f"{ty['longitudinal_peak_n']:.2f}",
                f"{ty['mu_fz_n']:.0f}",
                f"{ty['longitudinal_at_0p5_n']:.0f} at 0.5",
            ],
        ],
    )

    _rule("Constant radius (docs/physics.md#6-a-constant-radius-cornering-check) [m/s]")
    circles = constant_radius_limits([50.0, 100.0, 150.0])
    _table(
        [
            "R [m]",
            "measured",
            "axle bal.",
            "point mass",
            "axle+drag",
            "trim",
            "trim static",
            "qss",
            "meas/drag",
        ],
        [
            [
                f"{r['radius_m']:.0f}",
                f"{r['measured_mps']:.2f}",
                f"{r['axle_balance_mps']:.2f} ({r['limiting_axle']})",
                f"{r['point_mass_mps']:.2f}",
                f"{r['axle_drag_mps']:.2f}",
                f"{r['trimmed_bicycle_mps']:.2f}",
                f"{r['trimmed_bicycle_static_mps']:.2f}",
                f"{r['qss_mps']:.2f}",
                f"{100 * (r['measured_mps'] / r['axle_drag_mps'] - 1):+.2f} %",
            ]
            for r in circles
        ],
    )
    print()
    _table(
        [
            "R [m]",
            "body slip [deg]",
            "steer [deg]",
            "alpha_f [deg]",
            "alpha_r [deg]",
            "trim: slip / steer [deg]",
            "gear",
            "max |n| [m]",
            "run ended by",
        ],
        [
            [
                f"{r['radius_m']:.0f}",
                f"{r['body_slip_deg']:.2f}",
                f"{r['steer_deg']:.2f}",
                f"{r['alpha_front_deg']:.2f}",
                f"{r['alpha_rear_deg']:.2f}",
                f"{r['trim']['body_slip_deg']:.2f} / {r['trim']['steer_deg']:.2f}",
                r["gear"],
                f"{r['max_abs_offset_m']:.2f}",
                f"{r['fail_reason']} at {r['fail_time_s']:.1f} s",
            ]
            for r in circles
        ],
    )
    print(
        "\nmeasured: highest 2 s mean speed (scaled to radius R) while |n| <= 0.5 m, the rear "
        "below its peak slip angle\nand the speed (1 s mean) within 0.15 m/s of the 0.1 m/s^2 "
        "ramp. trim: steady bicycle with the body-x load\ntransfer the dynamics has; trim "
        "static: without it (as qss.cornering_limit_mps)."
    )

    _rule("Top speed (docs/physics.md#3-one-powertrain)")
    ts = top_speed_run()
    _table(
        ["quantity", "value"],
        [
            [
                "top speed, dynamics [m/s]",
                f"{ts['top_speed_mps']:.2f} "
                f"({3.6 * ts['top_speed_mps']:.1f} km/h) in gear {ts['gear_at_top']}",
            ],
            [
                "  engine / rear slip at top",
                f"{ts['engine_rpm_at_top']:.0f} rpm / {ts['slip_ratio_at_top']:.4f}",
            ],
            ["  change over the last 5 s [m/s]", f"{ts['change_last_5s_mps']:.4f}"],
            ["power/drag balance [m/s]", f"{ts['balance_mps']:.2f} in gear {ts['balance_gear']}"],
            [
                "  dynamics vs balance",
                f"{100 * (ts['top_speed_mps'] / ts['balance_mps'] - 1):+.2f} %",
            ],
            ["qss.top_speed_mps [m/s]", f"{ts['qss_top_speed_mps']:.2f}"],
        ],
    )
    print()
    _table(
        ["gear"] + [str(g + 1) for g in range(len(ts["per_gear_mps"]))],
        [
            ["balance [m/s]"] + [f"{v:.1f}" for v in ts["per_gear_mps"]],
            ["upshift at [m/s]"] + [f"{v:.1f}" for v in ts["upshift_speed_mps"]],
        ],
    )

    _rule("Standing start")
    ss = standing_start()
    _table(
        ["launch", "0-100 km/h [s]", "0-200 km/h [s]", "max rpm", "max slip ratio", "gears"],
        [
            [
                k,
                f"{v['t_100_s']:.3f}",
                f"{v['t_200_s']:.3f}",
                f"{v['max_engine_rpm']:.0f}",
                f"{v['max_slip_ratio']:.3f}",
                v["gears_used"],
            ]
            for k, v in ss.items()
        ],
    )

    _rule("QSS reference (docs/physics.md#qss-reference) [s]")
    q = [qss_lap_times(n) for n in names]
    _table(
        ["track", "axle model", "point mass", "difference", "max speed - limit [m/s]"],
        [
            [
                r["track"],
                f"{r['axle_s']:.3f}",
                f"{r['point_mass_s']:.3f}",
                f"{r['difference_s']:+.3f} ({100 * r['difference_s'] / r['point_mass_s']:+.2f} %)",
                f"{r['max_over_limit_mps']:.2e}",
            ]
            for r in q
        ],
    )

    conv = {n: convergence(n) for n in names}
    _rule("QSS driver (200 Hz physics, 50 Hz control) [s]")
    _table(
        ["track", "driver lap", "QSS lap", "gap", "gears", "max speed [m/s]"],
        [
            [
                n,
                f"{c['laps'][0]['lap_time_s']:.3f}",
                f"{c['laps'][0]['qss_lap_time_s']:.3f}",
                f"{100 * c['laps'][0]['gap']:+.2f} %",
                c["laps"][0]["gears_used"],
                f"{c['laps'][0]['max_speed_mps']:.2f}",
            ]
            for n, c in conv.items()
        ],
    )

    _rule("Integrator convergence: 200 Hz vs 400 Hz physics [s]")
    _table(
        ["track", "200 Hz", "400 Hz", "difference"],
        [
            [
                n,
                f"{c['lap_times_s'][0]:.4f}",
                f"{c['lap_times_s'][1]:.4f}",
                f"{100 * c['relative_difference']:.4f} %",
            ]
            for n, c in conv.items()
        ],
    )

    _rule("Friction ellipse along a QSS-driver lap: max hypot(Fx, Fy) / (mu Fz)")
    fr = [friction_use_along_lap(n) for n in names]
    _table(
        ["track", "steps", "front", "rear"],
        [
            [r["track"], r["steps"], f"{r['max_front_use']:.7f}", f"{r['max_rear_use']:.7f}"]
            for r in fr
        ],
    )

    _rule("float32 vs float64 (QSS driver, 200 Hz) [s]")
    out, err = float64.communicate(timeout=900)
    if float64.returncode != 0:
        raise RuntimeError(err[-3000:])
    laps64 = {r["track"]: r for r in parse_float64_laps(out)}
    _table(
        ["track", "float32", "float64", "difference"],
        [
            [
                n,
                f"{conv[n]['laps'][0]['lap_time_s']:.4f}",
                f"{laps64[n]['lap_time_s']:.4f}",
                f"{100 * abs(conv[n]['laps'][0]['lap_time_s'] / laps64[n]['lap_time_s'] - 1):.4f}"
                " %",
            ]
            for n in names
        ],
    )
    print(f"\n(report took {time.time() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
