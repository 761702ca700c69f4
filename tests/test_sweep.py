"""``f1lap-sweep``: trials planned from overrides and seeds, each a train.py run folder; a
second call skips what finished, resumes what was interrupted and keeps what failed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from agents import sweep
from agents.jaxrl.run import load_config

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "n_timesteps": 1000, "num_envs": 8, "num_steps": 8, "num_epochs": 1, "num_minibatches": 2,
    "pi_hidden": [8], "vf_hidden": [8], "episode_steps": 50, "updates_per_call": 4,
}  # fmt: skip
TRAIN = ["--algo", "ppo", "--backend", "jax", "--track", "short_circuit", "--timesteps", "512",
         "--eval-episodes", "1"]  # fmt: skip


@pytest.fixture
def tiny(tmp_path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"ppo": {"F1Lap-v0": TINY}}))
    return path


def sweep_cli(*args, timeout=900):
    return subprocess.run(
        [sys.executable, "-m", "agents.sweep", *map(str, args)],
        cwd=ROOT, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_overrides_read_as_yaml_with_nested_keys():
    text = "learning_rate=1e-4, env_kwargs.start=random,pi_hidden=[64, 64]"
    assert sweep.parse_overrides(text) == {
        "learning_rate": 1e-4,
        "env_kwargs": {"start": "random"},
        "pi_hidden": [64, 64],
    }  # fmt: skip
    for bad in ("learning_rate", "=3", "a b=1", ""):
        with pytest.raises(sweep.SweepError, match="--set"):
            sweep.parse_overrides(bad)
    assert sweep.variant_name("learning_rate=1e-4,gamma=0.99") == "learning_rate-1e-4-gamma-0.99"


def test_the_plan_is_a_trial_per_variant_and_seed_over_override_files(tmp_path, tiny):
    args = sweep.SweepArgs(out=tmp_path / "s", seeds=[0, 2], set=("gamma=0.9", "ent_coef=0.01"))
    trials = sweep.plan(args, [*TRAIN, "--config", str(tiny)])
    assert [(t.variant, t.seed) for t in trials] == [
        ("gamma-0.9", 0), ("gamma-0.9", 2), ("ent_coef-0.01", 0), ("ent_coef-0.01", 2),
    ]  # fmt: skip
    cfg, _, n_timesteps = load_config(trials[0].config)
    assert (cfg.gamma, cfg.num_envs, n_timesteps) == (0.9, 8, 1000)  # the base under the override
    assert load_config(trials[2].config)[0].ent_coef == 0.01
    command = trials[1].command()
    assert command[command.index("--seeds") + 1] == "2"
    assert command[command.index("--out") + 1] == str(tmp_path / "s" / "gamma-0.9" / "seed_2")
    assert command.count("--config") == 1 and str(tiny) not in command


@pytest.mark.parametrize(
    "seeds, overrides, train, message",
    [
        ([0], ("nokey=1",), [], "unknown key"),
        ([0], ("gamma=high",), [], "gamma"),
        ([0], (), ["--seeds", "3"], "--seeds after --"),
        ([0], (), ["--out", "x"], "--out after --"),
        ([0], (), ["--track", "nowhere"], "unknown track 'nowhere'"),
        ([1, 1], (), [], "--seeds 1 1"),
        ([0], ("gamma=0.9", "gamma=0.9"), [], "the same"),
    ],
)
def test_bad_sweeps_are_refused_naming_the_argument(
    tmp_path, tiny, seeds, overrides, train, message
):
    args = sweep.SweepArgs(out=tmp_path / "s", seeds=seeds, set=overrides)
    with pytest.raises(sweep.SweepError, match=message):
        sweep.plan(args, [*TRAIN, "--config", str(tiny), *train])


def fake_trial(tmp_path, script: str) -> sweep.Trial:
    class Scripted(sweep.Trial):
        def command(self, resume=None):
            return [sys.executable, "-c", script, str(self.folder), str(resume)]

    return Scripted("v", 0, tmp_path / "v.yaml", tmp_path / "v" / "seed_0", (), "jax")


WRITE_RECORD = (
    "import json, sys, pathlib; f = pathlib.Path(sys.argv[1]); "
    "(f / 'run.json').write_text(json.dumps({'status': 'finished', 'timesteps': 64, "
    "'wall_time_s': 1.0, 'qss_driver_lap_time_s': 50.0, 'resumed_from': sys.argv[2], "
    "'best_evaluation': {'completion_rate': 1.0, 'mean_lap_time_s': 49.0}}))"
)


def test_a_trial_reports_its_run_and_a_failure_keeps_the_earlier_folder(tmp_path):
    failing = fake_trial(tmp_path, "import sys; print('no road ahead'); sys.exit(3)")
    row = sweep.run_trial(failing)
    assert row["status"] == "failed (exit 3)" and row["error"] == "no road ahead"
    ok = fake_trial(tmp_path, WRITE_RECORD)
    row = sweep.run_trial(ok)  # the failed attempt moves aside; this one runs afresh
    assert (tmp_path / "v" / "seed_0.attempt1" / "sweep.log").read_text().strip() == "no road ahead"
    assert row["status"] == "finished" and row["mean_lap_time_s"] == 49.0
    assert row["gap_to_qss_driver"] == pytest.approx(49.0 / 50.0 - 1.0)
    assert sweep.run_trial(ok)["status"] == "finished (earlier)"  # not run again


def test_an_interrupted_trial_resumes_from_its_checkpoint(tmp_path):
    trial = fake_trial(tmp_path, WRITE_RECORD)
    trial.folder.mkdir(parents=True)
    (trial.folder / "run.json").write_text(json.dumps({"status": "terminated"}))
    (trial.folder / "checkpoint.npz").write_bytes(b"")
    sweep.run_trial(trial)
    record = json.loads((trial.folder / "run.json").read_text())
    assert record["resumed_from"] == str(trial.folder / "checkpoint.npz")
    assert not list(tmp_path.glob("v/seed_0.attempt*"))


def test_the_summary_aggregates_each_variant_over_its_seeds():
    rows = [
        dict(variant="a", seed=s, status="finished", env_steps=100, wall_time_s=60.0,
             completion_rate=c, mean_lap_time_s=lap, gap_to_qss_driver=None if lap is None
             else lap / 50.0 - 1.0, qss_driver_lap_time_s=50.0)
        for s, c, lap in ((0, 1.0, 48.0), (1, 0.5, 50.0), (2, 0.0, None))
    ]  # fmt: skip
    (a,) = sweep.aggregate(rows)
    assert (a["seeds"], a["finished"], a["lapping_seeds"]) == (3, 3, 2)
    assert a["mean_lap_time_s"] == 49.0 and (a["min_lap_time_s"], a["max_lap_time_s"]) == (48, 50)
    assert a["completion_rate"] == 0.5 and a["gap_to_qss_driver"] == pytest.approx(-0.02)
    text = sweep.summary_markdown(rows, [a])
    assert "| a | 3/3 | 50% | 49.000 (48.000-50.000) | -2.00% | 300 env steps, 3.0 min |" in text


@pytest.mark.slow
def test_a_local_sweep_writes_run_folders_and_its_summary(tmp_path, tiny):
    out = tmp_path / "sweep"
    done = sweep_cli("--out", out, "--local", "--set", "ent_coef=0.01", "--", *TRAIN,
                     "--config", tiny)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    folder = out / "ent_coef-0.01" / "seed_0"
    record = json.loads((folder / "run.json").read_text())
    assert (record["status"], record["timesteps"]) == ("finished", 512)
    assert record["hyperparams"]["ent_coef"] == 0.01 and record["hyperparams"]["num_envs"] == 8
    assert (folder / "final_model.zip").is_file() and (folder / "best_model.zip").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert [t["status"] for t in summary["trials"]] == ["finished"]
    again = sweep_cli("--out", out, "--local", "--set", "ent_coef=0.01", "--", *TRAIN,
                      "--config", tiny)  # fmt: skip
    assert "ent_coef-0.01 seed 0: finished (earlier)" in again.stdout


@pytest.mark.slow
def test_a_ray_sweep_runs_its_trials_as_ray_tasks(tmp_path, tiny):
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    done = sweep_cli("--out", out, "--seeds", 0, 1, "--", *TRAIN, "--config", tiny)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "2 trials on Ray" in done.stdout
    for s in (0, 1):
        record = json.loads((out / "base" / f"seed_{s}" / "run.json").read_text())
        assert (record["status"], record["seeds"]) == ("finished", [s])
