"""End-to-end smoke test of ``evaluate.py`` on a small budget: one QSS lap, a 20-frame video.

The script runs as a subprocess, as a user would run it. Software OpenGL is slow, so the video is
capped at 20 small frames (see ``docs/rendering.md``).
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

imageio = pytest.importorskip("imageio.v2")
mpl_image = pytest.importorskip("matplotlib.image")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "evaluate.py"

VIDEO_FPS, MAX_VIDEO_S, TIME_SCALE, WIDTH, HEIGHT = 20, 1.0, 20.0, 320, 240
PNGS = ("gg.png", "speed.png", "racing_line.png", "controls.png", "gear_rpm.png", "time_delta.png")
TOP_KEYS = {
    "track",
    "track_length_m",
    "closed",
    "episodes",
    "control_hz",
    "baseline_driver",
    "qss_reference",
    "plots",
    "optimal",
    "drivers",
}
OPTIMAL_KEYS = {
    "converged",
    "status",
    "lap_time_s",
    "sector_times_s",
    "top_speed_mps",
    "min_speed_mps",
    "gap_to_qss_reference_s",
    "gap_to_qss_reference_pct",
    "model",
    "ds_m",
    "num_intervals",
    "iterations",
    "solve_time_s",
}
# The coarsest mesh evaluate.py takes (47.95 s on seed_sector against 47.56 s at 20 m, its QSS
# reference 49.69 s): the smoke test checks the plumbing, not the OCP.
OPTIMAL_DS_M = 50
REFERENCE_KEYS = {"lap_time_s", "sector_times_s", "top_speed_mps", "min_speed_mps"}
DIAGNOSTIC_KEYS = {
    "top_speed_mps",
    "min_speed_mps",
    "time_off_track_s",
    "throttle_full_fraction",
    "brake_full_fraction",
    "steer_saturation_fraction",
    "steer_sign_changes_per_s",
    "gears_used",
}
DRIVER_KEYS = DIAGNOSTIC_KEYS | {
    "policy",
    "episodes",
    "completion_rate",
    "lap_time_mean_s",
    "lap_time_std_s",
    "lap_time_best_s",
    "sector_times_mean_s",
    "sector_times_best_s",
    "gap_to_qss_driver_s",
    "gap_to_qss_driver_pct",
    "gap_to_qss_reference_s",
    "gap_to_qss_reference_pct",
    "gap_to_optimal_s",
    "gap_to_optimal_pct",
    "video",
    "per_episode",
}
EPISODE_KEYS = DIAGNOSTIC_KEYS | {
    "episode",
    "start",
    "seed",
    "completed",
    "reason",
    "lap_time_s",
    "sector_times_s",
    "duration_s",
    "distance_m",
}


def run_evaluate(*args, timeout=300, cache_dir=None):
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    if cache_dir is not None:
        env["F1LAP_CACHE_DIR"] = str(cache_dir)
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory):
    out = tmp_path_factory.mktemp("evaluate") / "out"
    proc = run_evaluate(
        "--policy",
        "qss",
        "--track",
        "seed_sector",
        "--episodes",
        1,
        "--out",
        out,
        "--time-scale",
        TIME_SCALE,
        "--max-video-s",
        MAX_VIDEO_S,
        "--video-fps",
        VIDEO_FPS,
        "--video-size",
        f"{WIDTH}x{HEIGHT}",
        "--optimal-ds",
        OPTIMAL_DS_M,
        cache_dir=tmp_path_factory.mktemp("ocp_cache"),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, out


@pytest.fixture(scope="module")
def metrics(evaluation):
    _, out = evaluation

    def no_nan(name):
        raise ValueError(f"metrics.json holds {name}")

    return json.loads((out / "metrics.json").read_text(), parse_constant=no_nan)


@pytest.mark.slow
def test_runs_and_prints_summary(evaluation):
    proc, _ = evaluation
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.splitlines()
    assert any(line.split()[:1] == ["driver"] and "gap to qss" in line for line in lines)
    row = next(line for line in lines if line.split()[:1] == ["qss"])
    assert "1/1" in row and "+0.000 s" in row
    assert 45.0 < float(row.split()[1]) < 60.0


@pytest.mark.slow
def test_writes_exactly_the_expected_files(evaluation):
    _, out = evaluation
    expected = {"metrics.json", "report.md", "lap_qss.mp4", *PNGS}
    assert {p.name for p in out.iterdir()} == expected
    assert [p.name for p in out.parent.iterdir()] == ["out"]  # no temporary folder left


@pytest.mark.slow
def test_metrics_have_the_documented_keys(metrics):
    assert TOP_KEYS <= set(metrics)
    assert REFERENCE_KEYS <= set(metrics["qss_reference"])
    assert set(metrics["plots"].values()) == set(PNGS)
    assert list(metrics["drivers"]) == ["qss"] and metrics["baseline_driver"] == "qss"
    d = metrics["drivers"]["qss"]
    assert DRIVER_KEYS <= set(d)
    assert len(d["per_episode"]) == d["episodes"] == metrics["episodes"] == 1
    assert EPISODE_KEYS <= set(d["per_episode"][0])


@pytest.mark.slow
def test_metric_values_are_consistent(metrics):
    ref = metrics["qss_reference"]
    d = metrics["drivers"]["qss"]
    assert d["completion_rate"] == 1.0
    assert ref["lap_time_s"] <= d["lap_time_mean_s"] < 1.05 * ref["lap_time_s"]
    assert d["lap_time_best_s"] == d["lap_time_mean_s"]
    assert math.isclose(sum(d["sector_times_mean_s"]), d["lap_time_mean_s"], rel_tol=1e-6)
    assert math.isclose(sum(ref["sector_times_s"]), ref["lap_time_s"], rel_tol=1e-6)
    assert d["gap_to_qss_driver_s"] == 0.0 and d["gap_to_qss_driver_pct"] == 0.0
    gap = d["lap_time_mean_s"] - ref["lap_time_s"]
    assert math.isclose(d["gap_to_qss_reference_s"], gap, abs_tol=1e-9)
    assert math.isclose(d["gap_to_qss_reference_pct"], 100 * gap / ref["lap_time_s"], abs_tol=1e-9)
    assert 60.0 < d["top_speed_mps"] < 110.0 and 10.0 < d["min_speed_mps"] < 40.0
    assert d["time_off_track_s"] == 0.0
    for key in ("throttle_full_fraction", "brake_full_fraction", "steer_saturation_fraction"):
        assert 0.0 <= d[key] <= 1.0
    assert d["throttle_full_fraction"] > 0.2  # the seed sector is mostly flat out
    assert d["steer_sign_changes_per_s"] >= 0.0
    assert d["gears_used"] == sorted(d["gears_used"]) and d["gears_used"][0] >= 1
    assert len(d["gears_used"]) >= 3
    ep = d["per_episode"][0]
    assert ep["start"] == "standard" and ep["completed"] and ep["reason"] == "lap_completed"
    assert math.isclose(ep["distance_m"], metrics["track_length_m"], rel_tol=1e-6)


@pytest.mark.slow
def test_optimal_row_and_gaps_to_it(evaluation, metrics):
    proc, out = evaluation
    opt = metrics["optimal"]
    assert OPTIMAL_KEYS <= set(opt)
    assert opt["converged"], opt["status"]
    assert opt["ds_m"] == OPTIMAL_DS_M and opt["model"] == "axle"
    ref = metrics["qss_reference"]["lap_time_s"]
    assert opt["lap_time_s"] < ref  # it may use the whole width of the track
    assert math.isclose(sum(opt["sector_times_s"]), opt["lap_time_s"], rel_tol=1e-6)
    assert math.isclose(opt["gap_to_qss_reference_s"], opt["lap_time_s"] - ref, abs_tol=1e-9)
    d = metrics["drivers"]["qss"]
    assert math.isclose(
        d["gap_to_optimal_s"], d["lap_time_mean_s"] - opt["lap_time_s"], abs_tol=1e-9
    )
    assert d["gap_to_optimal_s"] > 0.0
    assert math.isclose(
        d["gap_to_optimal_pct"], 100 * d["gap_to_optimal_s"] / opt["lap_time_s"], abs_tol=1e-9
    )
    report = (out / "report.md").read_text()
    assert "| **optimal** (OCP) |" in report and "Gap to optimum" in report
    assert any(line.startswith("optimal (OCP)") for line in proc.stdout.splitlines())


UNSOLVED_OPTIMAL = """
import evaluate
opt = evaluate.optimal_failure("Infeasible_Problem_Detected", 5.0)
drivers = {"qss": evaluate.driver_summary("qss", [dict(
    completed=True, lap_time_s=50.0, sector_times_s=[10.0, 20.0, 20.0], top_speed_mps=90.0,
    min_speed_mps=20.0, time_off_track_s=0.0, throttle_full_fraction=0.5,
    brake_full_fraction=0.1, steer_saturation_fraction=0.0, steer_sign_changes_per_s=0.1,
    gears_used=[2, 3], reason="lap_completed")])}
evaluate.add_gaps(drivers, "qss", 49.0, opt["lap_time_s"])
assert drivers["qss"]["gap_to_optimal_s"] is None
m = {"track": "seed_sector", "track_length_m": 3100.0, "closed": False, "episodes": 1,
     "control_hz": 50.0, "qss_reference": {"lap_time_s": 49.0, "sector_times_s": [10, 20, 19],
                                           "top_speed_mps": 95.0, "min_speed_mps": 20.0},
     "plots": dict(evaluate.PLOT_FILES), "optimal": opt, "drivers": drivers}
print(evaluate.report_markdown(m))
"""


def test_an_unsolved_optimal_lap_is_reported_not_timed():
    """A failed OCP leaves no lap time and no gaps, and the report says why (a subprocess: the
    evaluate module imports JAX, which this test process keeps out)."""
    proc = subprocess.run(
        [sys.executable, "-c", UNSOLVED_OPTIMAL],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Optimal lap not available" in proc.stdout
    assert "Infeasible_Problem_Detected" in proc.stdout
    assert "| **optimal** (OCP) |" not in proc.stdout


@pytest.mark.slow
def test_pngs_are_real_images(evaluation):
    _, out = evaluation
    for name in PNGS:
        path = out / name
        assert path.stat().st_size > 10_000, name
        img = mpl_image.imread(path)
        assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 600, (name, img.shape)
        rgb = img[..., :3]
        assert rgb.std() > 0.05, name  # not a uniform canvas
        colours = np.unique((rgb.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
        assert len(colours) > 50, name  # lines, text, colour maps


@pytest.mark.slow
def test_video_has_the_expected_frames(evaluation, metrics):
    _, out = evaluation
    frames = imageio.mimread(out / "lap_qss.mp4")
    duration = metrics["drivers"]["qss"]["per_episode"][0]["duration_s"]
    whole_lap = math.floor(duration / (TIME_SCALE / VIDEO_FPS) + 1e-9) + 1
    expected = min(whole_lap, math.floor(MAX_VIDEO_S * VIDEO_FPS))
    assert len(frames) == expected == metrics["drivers"]["qss"]["video"]["frames"]
    assert frames[0].shape == (HEIGHT, WIDTH, 3)
    assert frames[0].astype(float).std() > 20.0  # sky, grass, road and car, not a blank frame
    assert not np.array_equal(frames[0], frames[-1])  # the car and the clock move


@pytest.mark.slow
def test_report_embeds_the_plots(evaluation):
    _, out = evaluation
    text = (out / "report.md").read_text()
    assert "| Driver |" in text and "| qss |" in text
    for name in PNGS:
        assert f"]({name})" in text
    assert "(lap_qss.mp4)" in text


def _corrupt_model(tmp_path):
    path = tmp_path / "broken.zip"
    path.write_bytes(b"this is not a zip archive")
    return path


@pytest.mark.parametrize(
    "case, args, message",
    [
        ("unknown policy", ["--policy", "nonsense"], "unknown driver"),
        ("unknown track", ["--track", "nordschleife"], "unknown track"),
        ("missing model", ["--policy", "{tmp}/missing.zip"], "not found"),
        ("corrupt model", ["--policy", "{corrupt}"], "not a stable-baselines3 model"),
        ("unwritable out", ["--out", "{tmp}/a_file/out"], "--out"),
        ("bad episodes", ["--episodes", "0"], "--episodes"),
        ("bad size", ["--video-size", "big"], "--video-size"),
        ("bad OCP mesh", ["--optimal-ds", "100"], "--optimal-ds"),
    ],
)
@pytest.mark.slow
def test_bad_input_exits_2_with_one_line(tmp_path, case, args, message):
    (tmp_path / "a_file").write_text("a file, not a folder")
    corrupt = _corrupt_model(tmp_path)
    args = [a.format(tmp=tmp_path, corrupt=corrupt) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    if "--episodes" not in args:
        args += ["--episodes", "1"]
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = run_evaluate(*args, "--no-video", timeout=120)
    assert proc.returncode == 2, (case, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, (case, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert lines[0].startswith("evaluate.py: error:") and message in lines[0], (case, lines)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_an_interrupt_lost_in_a_gc_callback_is_not_reported_but_others_are(capsys, monkeypatch):
    # A signal handled while a garbage-collector callback runs (JAX registers one) raises
    # there, and Python reports the lost exception as "Exception ignored in ..." with a
    # traceback; the run raises it again itself, so the report is silenced, and only it.
    from agents import interrupts

    class Finaliser:  # an object whose finaliser raises: Python's unraisable path
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    monkeypatch.setattr(sys, "unraisablehook", interrupts.quiet_lost_signal)
    monkeypatch.setattr(interrupts, "SIGNALLED", [2])
    Finaliser(KeyboardInterrupt())
    Finaliser(interrupts.Terminated())
    assert capsys.readouterr().err == ""
    Finaliser(ValueError("not a signal"))
    assert "ValueError: not a signal" in capsys.readouterr().err
    monkeypatch.setattr(interrupts, "SIGNALLED", [])
    Finaliser(KeyboardInterrupt())  # no signal came: not the run's own
    assert "KeyboardInterrupt" in capsys.readouterr().err


@pytest.mark.parametrize(
    "sig, status, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")]
)
@pytest.mark.slow
def test_an_interrupted_run_exits_with_one_line_and_leaves_nothing(tmp_path, sig, status, word):
    import signal
    import time

    work = tmp_path / "work"
    work.mkdir()
    out = work / "out"
    env = dict(os.environ, MUJOCO_GL="egl", F1LAP_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.Popen(
        [
            sys.executable,
            str(SCRIPT),
            "--policy",
            "qss",
            "--episodes",
            "2",
            "--no-video",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A test runner started in the background inherits SIGINT ignored, and so would the
        # child: give it the default handlers, as a run from a terminal has.
        preexec_fn=lambda: (
            signal.signal(signal.SIGINT, signal.SIG_DFL),
            signal.signal(signal.SIGTERM, signal.SIG_DFL),
        ),
    )
    deadline = time.monotonic() + 240
    while not list(work.glob(".out.tmp-*")):  # the run has started its work
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.2)
    time.sleep(2.0)
    proc.send_signal(getattr(signal, sig))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == status, stderr[-3000:]
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == f"evaluate.py: {word}"
    assert sorted(p.name for p in work.iterdir()) == []  # no staging folder, no --out


def test_text_files_are_written_under_a_fresh_temporary_name(tmp_path):
    from agents.track_evaluation import write_text

    target = tmp_path / "metrics.json"
    (tmp_path / ".metrics.json.tmp").mkdir()  # another run's fixed temporary name, in use
    write_text(target, "{}\n")
    assert target.read_text() == "{}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".metrics.json.tmp", "metrics.json"]


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("sig, status", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_whose_exception_a_gc_callback_swallowed_still_ends_the_run(
    tmp_path, monkeypatch, capsys, sig, status
):
    """Python discards an exception raised while a garbage-collector callback runs: a signal
    handled just then must still end the run, with its status and nothing written."""
    import gc
    import signal

    from agents import evaluation, interrupts

    def swallowing_callback(phase, info):
        if phase == "start":
            gc.callbacks.remove(swallowing_callback)
            interrupts.on_signal(getattr(signal, sig), None)  # raises; the gc discards it

    def fake_track(track, specs, learned, args, folder, vehicle):
        gc.callbacks.append(swallowing_callback)
        gc.collect()
        assert swallowing_callback not in gc.callbacks  # the callback ran, and raised
        (folder / "metrics.json").write_text("{}")
        return {}

    monkeypatch.setattr(evaluation, "evaluate_track", fake_track)
    monkeypatch.setattr(evaluation, "load_learned", lambda specs, track: {})
    out = tmp_path / "out"
    code = evaluation.main(["--policy", "qss", "--no-video", "--out", str(out)])
    assert code == status
    assert not out.exists() and not list(tmp_path.glob(".out.tmp-*"))
    assert (
        capsys.readouterr().err.strip().endswith("interrupted" if sig == "SIGINT" else "terminated")
    )
