"""The evaluation report: ``report.md`` (markdown) and the summary printed at the end.

Plain functions of the metrics dict of :mod:`f1_env.evaluation.metrics`.
"""

from __future__ import annotations

PLOT_FILES = {
    "gg": "gg.png",
    "speed": "speed.png",
    "racing_line": "racing_line.png",
    "controls": "controls.png",
    "gear_rpm": "gear_rpm.png",
    "time_delta": "time_delta.png",
}


def _f(x, fmt="{:.3f}", none="-"):
    return none if x is None else fmt.format(x)


def _gap(s, pct):
    return "-" if s is None else f"{s:+.3f} s ({pct:+.2f} %)"


def unfinished(d: dict) -> str:
    """How the episodes that did not finish ended, e.g. ``"off track x2"`` (or ``""``)."""
    reasons = [e["reason"] for e in d["per_episode"] if not e["completed"]]
    return ", ".join(f"{r.replace('_', ' ')} x{reasons.count(r)}" for r in dict.fromkeys(reasons))


def report_markdown(m: dict) -> str:
    ref = m["qss_reference"]
    kmh = 3.6
    lines = [
        f"# F1Lap evaluation: {m['track']}",
        "",
        f"Track `{m['track']}`: {m['track_length_m']:.0f} m, "
        f"{'closed circuit' if m['closed'] else 'open sector'}. "
        f"{m['episodes']} episode(s) per driver: episode 0 from the standard start, the rest "
        f"from randomized starts (the same for every driver). Deterministic policies, "
        f"{m['control_hz']:.0f} Hz control.",
        "",
        f"**QSS reference lap: {ref['lap_time_s']:.3f} s** (sectors "
        + " / ".join(f"{x:.3f}" for x in ref["sector_times_s"])
        + f" s; {ref['top_speed_mps'] * kmh:.1f} km/h top, {ref['min_speed_mps'] * kmh:.1f} "
        "km/h minimum).",
        "",
        "## Lap times",
        "",
        "| Driver | Completed | Lap time mean [s] | Best [s] | Gap to QSS driver | "
        "Gap to QSS reference | Gap to optimum | S1 / S2 / S3 mean [s] | Unfinished |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    opt = m.get("optimal")
    if opt is not None and opt["converged"]:
        lines.append(
            f"| **optimal** (OCP) | - | {opt['lap_time_s']:.3f} | {opt['lap_time_s']:.3f} | - | "
            f"{_gap(opt['gap_to_qss_reference_s'], opt['gap_to_qss_reference_pct'])} | - | "
            + " / ".join(f"{x:.3f}" for x in opt["sector_times_s"])
            + " | - |"
        )
    for name, d in m["drivers"].items():
        sectors = (
            "-"
            if d["sector_times_mean_s"] is None
            else " / ".join(f"{x:.3f}" for x in d["sector_times_mean_s"])
        )
        done = round(d["completion_rate"] * d["episodes"])
        lines.append(
            f"| {name} | {done}/{d['episodes']} ({100 * d['completion_rate']:.0f} %) | "
            f"{_f(d['lap_time_mean_s'])} | {_f(d['lap_time_best_s'])} | "
            f"{_gap(d['gap_to_qss_driver_s'], d['gap_to_qss_driver_pct'])} | "
            f"{_gap(d['gap_to_qss_reference_s'], d['gap_to_qss_reference_pct'])} | "
            f"{_gap(d['gap_to_optimal_s'], d['gap_to_optimal_pct'])} | {sectors} | "
            f"{unfinished(d) or '-'} |"
        )
    lines += [
        "",
        "## Driving",
        "",
        "| Driver | Top speed [km/h] | Min speed [km/h] | Off track [s] | Full throttle | "
        "Full brake | Steer at lock | Steer sign changes [1/s] | Gears used |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, d in m["drivers"].items():
        lines.append(
            f"| {name} | {d['top_speed_mps'] * kmh:.1f} | {d['min_speed_mps'] * kmh:.1f} | "
            f"{d['time_off_track_s']:.2f} | {100 * d['throttle_full_fraction']:.1f} % | "
            f"{100 * d['brake_full_fraction']:.1f} % | "
            f"{100 * d['steer_saturation_fraction']:.1f} % | "
            f"{d['steer_sign_changes_per_s']:.2f} | "
            f"{', '.join(str(g) for g in d['gears_used'])} |"
        )
    lines += [
        "",
        "Full throttle / brake: fraction of control steps with the pedal at >= 99 %. Steer at "
        "lock: |steer| >= 99 % of the steering lock. Off track: time with the car's centre "
        "beyond a track edge. Means over episodes; gaps compare mean lap times.",
        "",
    ]
    if opt is not None:
        if opt["converged"]:
            lines += [
                f"Optimal: the minimum-time lap of the same car from the same start "
                f"(`f1_env.optimal`, direct collocation on the environment's vehicle equations, "
                f"{opt['num_intervals']} intervals of {opt['ds_m']:g} m, IPOPT: {opt['status']}, "
                f"{opt['iterations']} iterations, {opt['solve_time_s']:.0f} s). It uses the whole "
                f"width of the track: a bound for the drivers (a local optimum of the discretised "
                f"problem).",
                "",
            ]
        else:
            lines += [
                f"**Optimal lap not available**: the minimum-time problem did not solve "
                f"({opt['status']}); no gaps to the optimum.",
                "",
            ]
    videos = [(n, d["video"]) for n, d in m["drivers"].items() if d["video"]]
    if videos:
        lines += ["## Videos (first episode)", ""]
        for name, v in videos:
            lines.append(
                f"- [{v['file']}]({v['file']}): {name}, {v['frames']} frames at "
                f"{v['fps']:g} fps, {v['time_scale']:g}x real time"
            )
        lines.append("")
    captions = {
        "speed": "Speed vs distance",
        "time_delta": "Time delta to the QSS driver",
        "racing_line": "Racing line",
        "gg": "g-g diagram",
        "controls": "Controls",
        "gear_rpm": "Gear and engine speed",
    }
    lines += ["## Plots (first episode)", ""]
    for key, caption in captions.items():
        lines += [f"### {caption}", "", f"![{caption}]({m['plots'][key]})", ""]
    return "\n".join(lines)


def print_summary(m: dict) -> None:
    ref = m["qss_reference"]["lap_time_s"]
    print(f"\n{m['track']}: QSS reference lap {ref:.3f} s, {m['episodes']} episode(s) per driver")
    header = (
        f"{'driver':<16} {'lap time [s]':>12} {'best [s]':>9} {'gap to qss':>20} "
        f"{'completed':>10}  unfinished"
    )
    print(header)
    print("-" * len(header))
    for name, d in m["drivers"].items():
        gap = (
            "-"
            if d["gap_to_qss_driver_s"] is None
            else f"{d['gap_to_qss_driver_s']:+.3f} s ({d['gap_to_qss_driver_pct']:+.2f} %)"
        )
        done = f"{round(d['completion_rate'] * d['episodes'])}/{d['episodes']}"
        print(
            f"{name:<16} {_f(d['lap_time_mean_s']):>12} {_f(d['lap_time_best_s']):>9} "
            f"{gap:>20} {done:>10}  {unfinished(d) or '-'}"
        )
    opt = m.get("optimal")
    if opt is not None:
        if opt["converged"]:
            print(
                f"{'optimal (OCP)':<16} {opt['lap_time_s']:>12.3f} {opt['lap_time_s']:>9.3f} "
                f"{'-':>20} {'-':>10}  -"
            )
            for name, d in m["drivers"].items():
                if d["gap_to_optimal_s"] is not None:
                    print(
                        f"  {name}: {d['gap_to_optimal_s']:+.3f} s "
                        f"({d['gap_to_optimal_pct']:+.2f} %) to the optimum"
                    )
        else:
            print(f"{'optimal (OCP)':<16} not available: {opt['status']}")
