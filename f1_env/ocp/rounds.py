"""The gear rounds of the minimum-time lap, and the verdict on them.

Each round solves the NLP with a fixed gear schedule, the first from a guess's speeds, each
next from the last round's lap (:func:`gear_rounds`); the rounds end when a lap implies the
schedule it was solved with. :func:`settle` then decides what the solve hands back: the lap
of the last solved schedule, unless an earlier round lapped faster (then the fastest round:
a lap slower than one the solve found is not the car's optimum), and converged only if it is
no slower than the QSS reference of the same car on the centreline, which is a feasible lap
of the same problem."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from f1_env.ocp.gears import (
    SHIFT_TOLERANCE_M,
    gear_schedule,
    same_shifts,
    within_shift_speeds,
)
from f1_env.ocp.ipopt import solve_nlp
from f1_env.ocp.model import NUM_STAGES
from f1_env.ocp.nlp import Problem
from f1_env.util import progress

# An axle-model solve stops after this many iterations without progress to a feasible point
# (ipopt.Stall), and the next gear schedule is made from where it stopped.
STALL_ITERATIONS = 50
FROM_COARSE_IPOPT = {"mu_init": 1e-3, "bound_push": 1e-5, "bound_frac": 1e-5}
# A round's lap may be this share slower than the fastest round's and still stand: a shift
# that moves by an interval from round to round moves the lap by milliseconds (Sakhir: 3 ms).
ROUND_LAP_TOLERANCE = 1e-3
# The QSS reference is a lap of the same car on the centreline; an optimum slower than it by
# more than this share is a local optimum or a failure, not the car's best.
QSS_LAP_TOLERANCE = 1e-6
# Each gear schedule after the first starts from the last solution and its multipliers,
# which are close: IPOPT's warm start, with the barrier started small.
WARM_START_IPOPT = {
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-6,
    "warm_start_slack_bound_push": 1e-6,
    "warm_start_mult_bound_push": 1e-6,
    "mu_init": 1e-4,
}


@dataclasses.dataclass
class Setup:
    """One mesh's NLP, ready for the gear rounds: its layout, scales, bounds and constraint
    bounds, the first guess ``z`` and the speed-time profile of its first gear schedule
    (``t_nodes``, ``speed_nodes``), IPOPT's options (``ipopt``; ``from_coarse`` for the first
    round from a coarser mesh's lap)."""

    model: str
    track_name: str
    layout: Any
    b: dict
    td: Any
    p64: Any
    s_nodes: np.ndarray
    s_stage: np.ndarray
    h: float
    gear0: int
    reg: tuple
    grip_margin: float
    deploy: bool
    slip_max: float | None
    scale: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    z: np.ndarray
    t_nodes: np.ndarray
    speed_nodes: np.ndarray
    ipopt: dict
    extra_ipopt: dict
    from_coarse: bool
    rounds: int


@dataclasses.dataclass
class Round:
    """One gear round: the solve's variables (physical ``z``), its problem and schedule, its
    lap [s], whether IPOPT converged, its status, and whether the lap implies the schedule it
    was solved with (``None`` until the next round's schedule is made)."""

    index: int
    z: np.ndarray
    prob: Any
    schedule: tuple
    lap_s: float
    converged: bool
    status: str
    implies_own: bool | None = None


@dataclasses.dataclass
class Rounds:
    """What the gear rounds gave: ``best`` (the last solved schedule's round, else the
    failed iterate), every round, whether the last schedule was its lap's own
    (``consistent``; ``grazed`` when only within the shift speeds' tolerance), the laps'
    speed-time traces, the solve time [s] and IPOPT's iterations."""

    best: Round
    rounds: list
    consistent: bool
    grazed: bool
    traces: list
    solve_time_s: float
    iterations: int


def gear_rounds(su: Setup) -> Rounds:
    """Solve the NLP of ``su`` with a gear schedule per round until a lap implies its own.
    One loop for the rounds: each round's start, multipliers and schedule come from the
    last's."""
    z, t_nodes, speed_nodes = su.z, su.t_nodes, su.speed_nodes
    total_time, total_iter, lam, lam_x = 0.0, 0, None, None
    schedule, best, stalled = None, None, False
    consistent, grazed = su.model != "axle", False
    done: list[Round] = []
    # A shift lies between collocation points (Radau: 1/3 and 1 of an interval), so its point
    # can move by an interval either way from round to round: two intervals apart (Sakhir,
    # 10 m: a shift cycling 16.7 m between two schedules, the lap by 3 ms).
    tolerance = max(SHIFT_TOLERANCE_M, 2.0 * su.h)
    used, traces = [], []  # the schedules solved with; the laps they gave
    # Hessian evaluations count IPOPT iterations for the progress bar.
    with progress.bar(desc=f"optimal lap {su.track_name}, IPOPT", unit="it") as pbar:
        for k in range(su.rounds + 1):
            new_schedule = implied_schedule(su, t_nodes, speed_nodes)
            own = schedule is not None and same_shifts(
                new_schedule[0], schedule[0], su.s_stage, tolerance
            )
            if schedule is not None and done:
                done[-1].implies_own = bool(own)
            if own:
                consistent = True  # the solution implies the schedule it was solved with
                break
            if k == su.rounds:
                if schedule is not None and su.model == "axle":
                    grazed = _grazes(su, schedule, t_nodes, speed_nodes, tolerance)
                    consistent = grazed
                    if done:
                        done[-1].implies_own = bool(grazed)
                break
            schedule = _unless_cycling(su, new_schedule, used, traces, tolerance)
            used.append(schedule)
            ipopt = _round_ipopt(su, k, lam_x)
            pbar.set_postfix_str(f"gear schedule {k + 1}/{su.rounds}")
            this, dt, lam, lam_x, stats = solve_round(
                su, k, schedule, z, ipopt, lam, lam_x, stalled, lambda: pbar.update(1)
            )
            total_time += stats["elapsed_s"]
            total_iter += int(stats.get("iter_count", 0))
            stalled = stalled or this.status.startswith("Stalled")
            done.append(this)
            best, stop = _kept(best, this, su.model)
            if stop:
                break
            z = this.z
            t_nodes, speed_nodes = _lap_trace(su, z, dt)
            traces.append((t_nodes, speed_nodes))
    return Rounds(best, done, consistent, grazed, traces, total_time, total_iter)


def _grazes(su: Setup, schedule, t_nodes, speed_nodes, tolerance) -> bool:
    """Whether the last lap, once the rounds are spent, still implies ``schedule`` within
    the shift speeds' tolerance. A lap that grazes a shift speed can move the shift by more
    than the tolerance, or make it in one round and not the next, for a change of its speed
    the mesh does not resolve (the 2022 car at Suzuka and Sakhir: a short burst into 8th; the
    upshift to 8th near top speed, moving 40 m; a downshift at an apex at its shift speed,
    60 m). Within 1 % of the lap's speeds (SHIFT_SPEED_TOLERANCE), the schedule is still its
    own."""
    return within_shift_speeds(
        schedule[0], su.s_nodes, t_nodes, speed_nodes, su.gear0, su.p64, su.s_stage, tolerance
    )


def _unless_cycling(su: Setup, new_schedule, used, traces, tolerance):
    """The schedule of the next round: ``new_schedule``, unless the iteration cycles between
    two schedules, each lap implying the other's (a shift a little beyond the tolerance either
    way): then the schedule of the mean of the two laps, between them."""
    if len(traces) >= 2 and same_shifts(new_schedule[0], used[-2][0], su.s_stage, tolerance):
        (t_a, v_a), (t_b, v_b) = traces[-2], traces[-1]
        return gear_schedule(su.s_nodes, 0.5 * (t_a + t_b), 0.5 * (v_a + v_b), su.gear0, su.p64)
    return new_schedule


def _round_ipopt(su: Setup, k, lam_x) -> dict:
    """IPOPT's options for round ``k``: warm from the last solution (its multipliers
    ``lam_x``), else cold."""
    if lam_x is not None:
        return {**su.ipopt, **WARM_START_IPOPT, **su.extra_ipopt}
    if su.from_coarse and k == 0:
        # A lap solved on the coarser mesh is a close guess: the barrier starts small so that
        # it is not pushed away from the bounds it touches (there are no multipliers to carry
        # over).
        return {**su.ipopt, **FROM_COARSE_IPOPT, **su.extra_ipopt}
    return su.ipopt


def _kept(best: Round | None, this: Round, model: str) -> tuple[Round, bool]:
    """``(best, stop)`` after round ``this``: the round the rounds hand back so far, and
    whether they stop there (the point mass has one round)."""
    if this.converged:
        return this, model != "axle"
    if best is not None and best.converged:
        # keep the last solved schedule's lap; say why it stopped there
        status = f"{best.status} (the next gear schedule: {this.status})"
        return dataclasses.replace(best, status=status), True
    # A schedule made from a slower lap can hold a gear into the rev limiter, whose kink
    # stalls IPOPT near the solution. The iterate is still a good guess of the speeds: try
    # again with the schedule it implies (while rounds are left).
    return this, model != "axle" or not np.all(np.isfinite(this.z))


def _lap_trace(su: Setup, z, dt):
    """``(t_nodes [s], speed_nodes [m/s])``, the speed-time trace at the mesh nodes of the lap
    ``z`` (physical) with interval times ``dt``."""
    t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
    _, ys = su.layout.stage_states(z)
    return t_nodes, np.concatenate([[su.b["x0"][2]], ys[:, -1, 2]])


def implied_schedule(su: Setup, t_nodes, speed_nodes):
    """The gear schedule of the lap ``(t_nodes [s], speed_nodes [m/s])``: the gearbox run
    along it (:func:`.gears.gear_schedule`); the point mass has no gears."""
    if su.model == "axle":
        return gear_schedule(su.s_nodes, t_nodes, speed_nodes, su.gear0, su.p64)
    return (np.zeros((su.layout.n_int, NUM_STAGES), np.int32), np.zeros(su.layout.n_int))


def solve_round(su: Setup, k, schedule, z, ipopt, lam, lam_x, stalled, on_iteration):
    """Gear round ``k``: the NLP with ``schedule`` from ``z`` (physical; IPOPT's multipliers
    ``lam``, ``lam_x`` when warm). Returns ``(round, interval times [s], lam, lam_x, stats)``,
    the multipliers for the next round (None after a failed solve)."""
    prob = Problem(
        su.model,
        su.layout,
        su.b["y_scale"],
        su.b["u_scale"],
        su.p64,
        su.td,
        su.s_nodes,
        su.h,
        schedule,
        su.reg,
        su.grip_margin,
        energy_limit=su.deploy,
        max_slip_ratio=su.slip_max,
    )
    z_s, lam_next, stats, elapsed, lam_x_next = solve_nlp(
        prob,
        z / su.scale,
        su.lo / su.scale,
        su.hi / su.scale,
        su.lbg,
        su.ubg,
        ipopt,
        lam,
        on_iteration=on_iteration,
        lam_x0=lam_x,
        stall_iterations=STALL_ITERATIONS if su.model == "axle" and not stalled else None,
    )
    status = str(stats.get("return_status", "unknown"))
    if status == "User_Requested_Stop":  # by the stall test of solve_nlp
        status = f"Stalled ({STALL_ITERATIONS} iterations without progress)"
        # once: the next schedules' solves run to the end
    converged = bool(stats.get("success", False)) and status in (
        "Solve_Succeeded",
        "Solved_To_Acceptable_Level",
    )
    # warm-start the next schedule from a solution, cold after a failed solve
    lam, lam_x = (lam_next, lam_x_next) if converged else (None, None)
    dt = prob.interval_times(z_s)
    this = Round(k, z_s * su.scale, prob, schedule, float(np.sum(dt)), converged, status)
    return this, dt, lam, lam_x, dict(stats, elapsed_s=elapsed)


def settle(result: Rounds, qss_lap_s: float | None) -> tuple[Round, bool, bool, str]:
    """``(round, converged, consistent, status)``: the round the solve hands back and the
    verdict on it. The last solved schedule's round stands unless an earlier converged round
    lapped faster by more than ``ROUND_LAP_TOLERANCE`` (then that round, with its own
    consistency); it counts as converged only if IPOPT converged and its lap is no slower
    than ``qss_lap_s`` (the QSS reference on the same terms; ``None``: no such reference)."""
    chosen, consistent = result.best, result.consistent
    status = chosen.status
    solved = [r for r in result.rounds if r.converged and np.isfinite(r.lap_s)]
    if chosen.converged and solved:
        fastest = min(solved, key=lambda r: r.lap_s)
        if chosen.lap_s > fastest.lap_s * (1.0 + ROUND_LAP_TOLERANCE):
            status = (
                f"{fastest.status} (gear round {fastest.index + 1} of {len(result.rounds)}, "
                f"the fastest: {fastest.lap_s:.3f} s; round {chosen.index + 1} lapped "
                f"{chosen.lap_s:.3f} s; {chosen.status})"
            )
            chosen, consistent = fastest, bool(fastest.implies_own)
    converged = chosen.converged
    if converged and qss_lap_s is not None and chosen.lap_s > qss_lap_s * (1 + QSS_LAP_TOLERANCE):
        converged = False
        status = (
            f"Slower_Than_QSS_Reference ({status}: the lap of {chosen.lap_s:.3f} s is slower "
            f"than the QSS reference's {qss_lap_s:.3f} s on the centreline, a feasible lap of "
            "the same car: a local optimum, not the car's best)"
        )
    return chosen, converged, bool(consistent and converged), status
