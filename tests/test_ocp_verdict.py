"""The verdict of :func:`f1_env.ocp.min_time_lap` on its gear rounds
(:func:`f1_env.ocp.rounds.settle`): a lap slower than the QSS reference, or than a lap a
round found, is never handed back as converged."""

import numpy as np

from f1_env.ocp import rounds


def fake_rounds(laps, converged=None, implies_own=None, best=-1, consistent=True):
    n = len(laps)
    converged = [True] * n if converged is None else converged
    implies_own = [False] * (n - 1) + [consistent] if implies_own is None else implies_own
    done = [
        rounds.Round(k, np.full(3, float(k)), f"prob {k}", (f"schedule {k}",), lap, ok,
                     "Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded", own)
        for k, (lap, ok, own) in enumerate(zip(laps, converged, implies_own))
    ]  # fmt: skip
    return rounds.Rounds(done[best], done, consistent, False, [], 1.0, 10)


def test_a_lap_slower_than_the_qss_reference_is_never_converged():
    chosen, converged, consistent, status = rounds.settle(fake_rounds([95.0]), qss_lap_s=94.3)
    assert not converged and not consistent
    assert status.startswith("Slower_Than_QSS_Reference") and "94.300" in status
    assert "95.000" in status


def test_a_lap_faster_than_the_qss_reference_stands():
    chosen, converged, consistent, status = rounds.settle(fake_rounds([90.0, 89.0]), 94.3)
    assert converged and consistent and chosen.index == 1 and status == "Solve_Succeeded"


def test_the_fastest_round_is_kept_when_a_later_one_is_slower():
    """Monza with the 2022 car: round 1 lapped 87.11 s, the last solved round 107.76 s."""
    result = fake_rounds([87.11, 107.76], implies_own=[False, False], consistent=False)
    chosen, converged, consistent, status = rounds.settle(result, 94.30)
    assert chosen.index == 0 and chosen.lap_s == 87.11 and converged and not consistent
    assert "gear round 1 of 2, the fastest: 87.110 s" in status and "107.760" in status
    # ... and when every round is slower than the reference, none is converged
    chosen, converged, _, status = rounds.settle(fake_rounds([99.0, 107.76]), 94.30)
    assert chosen.index == 0 and not converged and "Slower_Than_QSS_Reference" in status


def test_rounds_within_the_tolerance_keep_the_last_consistent_lap():
    laps = [90.0, 90.0 * (1 + 0.5 * rounds.ROUND_LAP_TOLERANCE)]
    chosen, converged, consistent, _ = rounds.settle(fake_rounds(laps), 94.3)
    assert chosen.index == 1 and converged and consistent


def test_a_failed_solve_stays_failed_and_no_reference_skips_the_check():
    result = fake_rounds([80.0], converged=[False], consistent=False)
    _, converged, _, status = rounds.settle(result, 94.3)
    assert not converged and status == "Maximum_Iterations_Exceeded"
    _, converged, _, _ = rounds.settle(fake_rounds([95.0]), qss_lap_s=None)
    assert converged


def test_a_cached_lap_slower_than_the_qss_reference_is_solved_again(tmp_path, monkeypatch):
    """A lap cached as converged before the verdict existed is not handed back as such."""
    import dataclasses

    from f1_env.ocp import cache, solve
    from f1_env.ocp.result import OptimalLap
    from f1_env.physics.params import VehicleParams
    from f1_env.track.geometry import Track

    track = Track.from_corners([(50, 60, 90, 100, 40.0)], 200.0, 6.0, False, start_speed_mps=40.0)
    params = VehicleParams()
    options = solve._options(
        track, params, model="axle", ds_m=20.0, edge_margin_m=solve.WHOLE_CAR_MARGIN_M,
        grip_margin=solve.GRIP_MARGIN, start_speed_mps=None, max_iter=500, gear_iterations=5,
        tol=1e-8, continuation=True, max_slip_ratio=None, starts=1,
    )  # fmt: skip
    arrays = {name: np.zeros(11) for name in OptimalLap._ARRAYS}
    lap = OptimalLap(track_name=track.name, model="axle", converged=True, status="Solve_Succeeded",
                     lap_time_s=12.0, qss_lap_time_s=10.0, iterations=1, solve_time_s=1.0,
                     num_intervals=10, options=options, **arrays)  # fmt: skip
    key = cache.cache_key(track, params, options)
    solved = dataclasses.replace(lap, lap_time_s=9.0, status="solved again")
    monkeypatch.setattr(solve, "_solve", lambda *args, **kwargs: solved)
    cache.cache_store(tmp_path, key, lap)  # 12 s, slower than the reference's 10 s
    again = solve.min_time_lap(track, params, ds_m=20.0, cache=tmp_path)
    assert again.status == "solved again" and again.lap_time_s == 9.0
    assert solve.min_time_lap(track, params, ds_m=20.0, cache=tmp_path).status == "solved again"
