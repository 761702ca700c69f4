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


def _m(x: float) -> str:
    return f"{round(x, 1) or 0.0:+.1f}"  # no "-0.0"


def _n_range(w) -> str:
    return "-" if w is None or w["n_min_m"] is None else f"{_m(w['n_min_m'])}..{_m(w['n_max_m'])}"


def _corner_table(c: dict, learned: list[str], optimal: bool) -> list[str]:
    base = c["baseline"]
    head = ["Corner", "Road [m]", f"{base}: n used [m]"]
    if optimal:
        head += [f"{base}: Δ to optimum [s]", "optimum: n used [m]"]
    for name in learned:
        head += [f"{name}: Δ to QSS driver [s]"]
        head += [f"{name}: Δ to optimum [s]"] if optimal else []
        head += [f"{name}: n used [m]"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
    delta = lambda x: _f(x, "{:+.3f}")
    for w in c["windows"]:
        d = w["drivers"]
        row = [
            f"T{w['corner']} {w['s_start_m']:.0f}-{w['s_end_m']:.0f} m, "
            f"R {w['min_radius_m']:.0f} m",
            f"{_m(-w['half_width_right_m'])}..{_m(w['half_width_left_m'])}",
            _n_range(d[base]),
        ]
        if optimal:
            row += [delta(d[base]["delta_to_optimal_s"]), _n_range(w["optimal"])]
        for name in learned:
            row += [delta(d[name]["delta_to_baseline_s"])]
            row += [delta(d[name]["delta_to_optimal_s"])] if optimal else []
            row += [_n_range(d[name])]
        lines.append("| " + " | ".join(row) + " |")
    t = c["totals"]["drivers"]
    row = ["**Total**", "", ""]
    if optimal:
        row += [delta(t[base]["delta_to_optimal_s"]), ""]
    for name in learned:
        row += [delta(t[name]["delta_to_baseline_s"])]
        row += [delta(t[name]["delta_to_optimal_s"])] if optimal else []
        row += [""]
    lines.append("| " + " | ".join(row) + " |")
    return lines


def corners_markdown(c: dict) -> list[str]:
    """The "Corners" section of report.md from the ``corners`` entry of metrics.json."""
    lines = ["## Corners", ""]
    if not c["windows"]:
        return lines + ["No corners found on this track.", ""]
    base = c["baseline"]
    optimal = any(w["optimal"] is not None for w in c["windows"])
    learned = [name for name in c["windows"][0]["drivers"] if name != base]
    lines += [
        f"Where each driver gains or loses time (first episode, standard start). A corner's "
        f"window runs from {c['pad_before_m']:g} m before its curvature (the braking zone) to "
        f"{c['pad_after_m']:g} m after it (where two corners are closer, the straight between "
        f"them is shared in that proportion). Δ is a driver's time through the window minus "
        f"that of the QSS driver ({base}){' or of the optimal lap' if optimal else ''} through "
        f"the same window: negative = faster. n used: the range of the car's lateral offset "
        f"from the centreline in the window, + left; Road: the narrowest road there, right "
        f"edge..left edge. Total: the sum over the corners; '-' where a run did not cover a "
        f"window.",
        "",
    ]
    groups = [learned] if len(learned) <= 2 else [[name] for name in learned]
    for group in groups:
        if len(groups) > 1:
            lines += [f"### {group[0]}", ""]
        lines += _corner_table(c, group, optimal) + [""]
    return lines


_KMH = 3.6  # km/h per m/s


def report_markdown(m: dict) -> str:
    """report.md from the metrics dict of metrics.json."""
    lines = _summary_markdown(m) + _lap_times_markdown(m) + _driving_markdown(m)
    if m.get("optimal") is not None:
        lines += _optimal_note(m["optimal"])
    if m.get("corners") is not None:
        lines += corners_markdown(m["corners"])
    lines += _videos_markdown(m) + _plots_markdown(m)
    return "\n".join(lines)


def _summary_markdown(m: dict) -> list[str]:
    """The title, the track, the episodes and the QSS reference lap."""
    ref = m["qss_reference"]
    return [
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
        + f" s; {ref['top_speed_mps'] * _KMH:.1f} km/h top, {ref['min_speed_mps'] * _KMH:.1f} "
        "km/h minimum).",
        "",
    ]


def _lap_times_markdown(m: dict) -> list[str]:
    """The "Lap times" table: the optimal lap (when solved) and each driver."""
    lines = [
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
    return lines


def _driving_markdown(m: dict) -> list[str]:
    """The "Driving" table (speeds, pedals, steering, gears) and what its columns mean."""
    lines = [
        "",
        "## Driving",
        "",
        "| Driver | Top speed [km/h] | Min speed [km/h] | Off track [s] | Full throttle | "
        "Full brake | Steer at lock | Steer sign changes [1/s] | Gears used |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, d in m["drivers"].items():
        lines.append(
            f"| {name} | {d['top_speed_mps'] * _KMH:.1f} | {d['min_speed_mps'] * _KMH:.1f} | "
            f"{d['time_off_track_s']:.2f} | {100 * d['throttle_full_fraction']:.1f} % | "
            f"{100 * d['brake_full_fraction']:.1f} % | "
            f"{100 * d['steer_saturation_fraction']:.1f} % | "
            f"{d['steer_sign_changes_per_s']:.2f} | "
            f"{', '.join(str(g) for g in d['gears_used'])} |"
        )
    return lines + [
        "",
        "Full throttle / brake: fraction of control steps with the pedal at >= 99 %. Steer at "
        "lock: |steer| >= 99 % of the steering lock. Off track: time with the car's centre "
        "beyond a track edge. Means over episodes; gaps compare mean lap times.",
        "",
    ]


def _optimal_note(opt: dict) -> list[str]:
    """How the optimal lap was solved, or why it is not available."""
    if opt["converged"]:
        return [
            f"Optimal: the minimum-time lap of the same car from the same start "
            f"(`f1_env.ocp`, direct collocation on the environment's vehicle equations, "
            f"{opt['num_intervals']} intervals of {opt['ds_m']:g} m, IPOPT: {opt['status']}, "
            f"{opt['iterations']} iterations, {opt['solve_time_s']:.0f} s). It uses the whole "
            f"width of the track: a bound for the drivers (a local optimum of the discretised "
            f"problem).",
            "",
        ]
    return [
        f"**Optimal lap not available**: the minimum-time problem did not solve "
        f"({opt['status']}); no gaps to the optimum.",
        "",
    ]


def _videos_markdown(m: dict) -> list[str]:
    """The "Videos" section (empty where no driver was recorded)."""
    videos = [(n, d["video"]) for n, d in m["drivers"].items() if d["video"]]
    if not videos:
        return []
    lines = ["## Videos (first episode)", ""]
    for name, v in videos:
        lines.append(
            f"- [{v['file']}]({v['file']}): {name}, {v['frames']} frames at "
            f"{v['fps']:g} fps, {v['time_scale']:g}x real time"
        )
    return lines + [""]


def _plots_markdown(m: dict) -> list[str]:
    """The "Plots" section: each plot of ``m["plots"]`` under its caption."""
    captions = {
        "speed": "Speed vs distance",
        "time_delta": "Time delta to the QSS driver",
        "racing_line": "Racing line",
        "gg": "g-g diagram",
        "controls": "Controls",
        "gear_rpm": "Gear and engine speed",
    }
    lines = ["## Plots (first episode)", ""]
    for key, caption in captions.items():
        lines += [f"### {caption}", "", f"![{caption}]({m['plots'][key]})", ""]
    return lines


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
