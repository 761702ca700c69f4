"""The command behind ``evaluate.py``: its arguments, the drivers, and the output folder
(staged, then moved into place). What it makes of each track is
:mod:`agents.track_evaluation`; the metrics and the report are the plain functions of
:mod:`f1_env.evaluation`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from agents import arguments, interrupts
from agents.drivers import DriverLoadError, load_driver, pretrained_path
from agents.interrupts import Terminated
from agents.track_evaluation import BASELINE, evaluate_track
from f1_env.envs import core
from f1_env.evaluation.report import print_summary
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.util import jax_cache

DESCRIPTION = (
    "Evaluate F1Lap drivers against the clock and the QSS reference: metrics, plots and videos."
)
DEFAULT_OUT = Path("results")
DEFAULT_TRACK = "seed_sector"


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr, exit status 2."""


# ----------------------------------------------------------------------------------------------
# Arguments


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a valid {kind.__name__}: {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
        return value

    return parse


def _size(text):
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or min(int(m[1]), int(m[2])) < 16:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (each >= 16 px), got {text!r}")
    return int(m[1]), int(m[2])


def _arg(help: str, **more):
    return {"help": help, **more}


@dataclasses.dataclass(frozen=True)
class EvalArgs:
    """What to evaluate and where to write it: the command line of ``evaluate.py``
    (:func:`agents.arguments.parse`)."""

    policies: tuple[str, ...] = dataclasses.field(  # driver specs as given (empty: defaults)
        default=(),
        metadata=_arg(
            "qss, ppo, sac, ppo_scratch, any (trained on procedural circuits) or a model .zip "
            "path; repeatable (default: qss and the shipped ppo)",
            flag="--policy",
            action="append",
            metavar="SPEC",
        ),
    )
    tracks: tuple[str, ...] = dataclasses.field(  # track names (f1_env.track.builtin)
        default=(DEFAULT_TRACK,),
        metadata=_arg(
            f"track name, repeatable (default: {DEFAULT_TRACK}; known: {tracks.known_text()})",
            flag="--track",
            action="append",
            metavar="NAME",
        ),
    )
    # episodes per driver and track: 0 = standard start, then randomized
    episodes: int = dataclasses.field(
        default=5,
        metadata=_arg("episodes per driver and track (default: 5)", type=_positive(int)),
    )
    out: Path = dataclasses.field(  # output folder
        default=DEFAULT_OUT, metadata=_arg("output folder (default: results/)")
    )
    video: bool = dataclasses.field(  # write lap_<driver>.mp4
        default=True, metadata=_arg("write lap_<driver>.mp4 (default: yes)")
    )
    time_scale: float = dataclasses.field(  # sim seconds per video second
        default=2.0,
        metadata=_arg("sim seconds per video second (default: 2)", type=_positive(float)),
    )
    video_fps: float = dataclasses.field(  # video frame rate [1/s]
        default=30.0, metadata=_arg("video frame rate (default: 30)", type=_positive(float))
    )
    # cap on the video length [s of video]; None = whole lap
    max_video_s: float | None = dataclasses.field(
        default=None,
        metadata=_arg(
            "cap on the video length in seconds of video (default: whole lap)",
            type=_positive(float),
        ),
    )
    video_size: tuple[int, int] = dataclasses.field(  # (width, height) [px]
        default=(640, 480),
        metadata=_arg("video frame size in pixels (default: 640x480)", type=_size, metavar="WxH"),
    )
    optimal: bool = dataclasses.field(  # solve (or read from the cache) the minimum-time lap
        default=True,
        metadata=_arg(
            "add the minimum-time (OCP) lap and every driver's gap to it (default: yes; cached "
            "after the first solve)"
        ),
    )
    optimal_ds_m: float = dataclasses.field(  # its mesh spacing [m]
        default=5.0,
        metadata=_arg(
            "mesh spacing of the OCP in metres (default: 5)",
            flag="--optimal-ds",
            type=_positive(float),
            metavar="M",
        ),
    )


def parse_args(argv=None) -> EvalArgs:
    a = arguments.parse(
        EvalArgs, argv, prog="evaluate.py", description=DESCRIPTION, error=UsageError
    )
    if not 0.5 <= a.optimal_ds_m <= 50.0:
        raise UsageError(f"argument --optimal-ds: must be in [0.5, 50] m, got {a.optimal_ds_m!r}")
    return dataclasses.replace(a, tracks=a.tracks or (DEFAULT_TRACK,))


# ----------------------------------------------------------------------------------------------
# Drivers


def _check_spaces(driver, spec: str) -> None:
    model = getattr(driver, "model", None)
    if model is None:
        return
    obs = getattr(model.observation_space, "shape", None)
    act = getattr(model.action_space, "shape", None)
    if obs != (core.OBS_SIZE,) or act != (3,):
        raise UsageError(
            f"policy {spec!r}: model expects observations {obs} and actions {act}, "
            f"F1Lap-v0 has ({core.OBS_SIZE},) and (3,)"
        )


def resolve_policies(specs: tuple[str, ...]) -> tuple[list[str], str | None]:
    """The driver specs to run (the QSS baseline first, no repeats) and a note, if any."""
    note = None
    if not specs:
        specs = (BASELINE, "ppo")
        if not pretrained_path("ppo").is_file():
            specs = (BASELINE,)
            note = (
                f"note: no shipped PPO driver at {_display(pretrained_path('ppo'))}; "
                "evaluating the QSS driver only"
            )
    ordered = [BASELINE] + [s for s in specs if s != BASELINE]
    return list(dict.fromkeys(ordered)), note


def load_learned(specs: list[str], track) -> dict[str, object]:
    """Load every non-QSS driver once (they do not depend on the track)."""
    out = {}
    for spec in specs:
        if spec == BASELINE:
            continue
        try:
            driver = load_driver(spec, track)  # imports torch only for a model file that exists
        except DriverLoadError as exc:
            raise UsageError(f"policy {spec!r}: {exc}") from None
        import torch

        torch.set_num_threads(1)  # many small forward passes; threads only contend
        _check_spaces(driver, spec)
        out[spec] = driver
    return out


# ----------------------------------------------------------------------------------------------
# Output folder


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def make_staging(out: Path) -> Path:
    """A fresh temporary folder beside ``out`` (same file system, so the final moves are
    renames); checks that ``out`` can be written."""
    out = out.expanduser()
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: folder is not writable")
    parent = out.absolute().parent
    for folder in (parent, *parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise UsageError(f"--out {out}: {folder} is a file, not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{out.name or 'out'}.tmp-", dir=parent))
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def commit(staging: Path, out: Path) -> list[Path]:
    """Move every file of ``staging`` into ``out`` (reports last); returns the final paths."""
    files = sorted(
        (p for p in staging.rglob("*") if p.is_file()),
        key=lambda p: (p.suffix in (".json", ".md"), str(p)),
    )
    moved = []
    for src in files:
        dst = out / src.relative_to(staging)
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)
        moved.append(dst)
    return moved


# ----------------------------------------------------------------------------------------------
# The command


def run(args: EvalArgs) -> int:
    from f1_env.util import jax_runtime

    jax_runtime.run_inline()  # the laps step a jitted core.step from Python, as the env does
    t_start = time.perf_counter()
    for name in args.tracks:
        if not tracks.is_known(name):
            raise UsageError(f"--track {name!r}: unknown track; known: {tracks.known_text()}")
    track_objs = [tracks.get(name) for name in dict.fromkeys(args.tracks)]
    specs, note = resolve_policies(args.policies)
    staging = make_staging(args.out)
    try:
        learned = load_learned(specs, track_objs[0])
        if note:
            print(note, flush=True)
        vehicle = VehicleParams()
        results = []
        for track in track_objs:
            folder = staging / track.name if len(track_objs) > 1 else staging
            results.append(evaluate_track(track, specs, learned, args, folder, vehicle))
        interrupts.raise_if_signalled()
        moved = commit(staging, args.out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for m in results:
        print_summary(m)
    print(
        f"\nwrote {len(moved)} files to {_display(args.out)}/ in "
        f"{time.perf_counter() - t_start:.0f} s"
    )
    return 0


def main(argv=None) -> int:
    """Exit status: 0 done, 2 bad input, 130 interrupted (SIGINT), 143 terminated (SIGTERM);
    an interrupted or terminated run prints one line and leaves ``--out`` as it was."""
    try:
        with interrupts.signals_raised():
            return run(parse_args(argv))
    except UsageError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("evaluate.py: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("evaluate.py: terminated", file=sys.stderr)
        return 143


def console_main() -> None:
    """``evaluate.py`` and the ``f1lap-evaluate`` console script: run, then exit with the
    status. After an interrupt the interpreter's teardown is skipped: JAX's and MuJoCo's
    native threads may be mid-call, and tearing down under them can crash the process."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, before mujoco loads
    jax_cache.enable()
    status = main()
    if status in (130, 143):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
