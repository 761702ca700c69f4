"""Evaluate F1Lap drivers against the clock and the QSS reference: metrics, plots and videos.

Usage::

    python evaluate.py              # QSS + shipped PPO on seed_sector -> results/
    python evaluate.py --policy sac --policy runs/x.zip --track gp_circuit --episodes 3
    python evaluate.py --no-video --out /tmp/eval
    python evaluate.py --no-optimal            # skip the minimum-time (OCP) lap

Every driver (``--policy``: ``qss``, ``ppo``, ``sac`` -- the shipped drivers in
``agents/pretrained/`` -- or a stable-baselines3 model ``.zip``) drives ``--episodes`` laps of
every ``--track`` with its deterministic policy: episode 0 from the standard start, episodes
1..N-1 from randomized starts (``core.make_params(..., randomize_start=True)``, seed = episode
index), the same starts for every driver. The QSS driver is always evaluated too: it is the
baseline of the gaps and of the time-delta plot. With no ``--policy`` the drivers are ``qss``
and the shipped ``ppo`` (``qss`` alone, with a note, while no PPO driver is shipped).

The **optimal** row is the minimum-time lap of the same car from the same start
(:func:`f1_env.ocp.min_time_lap`, mesh ``--optimal-ds`` metres), using the whole width of
the track: the bound for the drivers (a local optimum of the discretised problem); every driver
gets its gap to it. OCP results are cached on disk
(:func:`f1_env.ocp.cache_dir`, ``$F1LAP_CACHE_DIR`` overrides), so only the first run per
track and car pays for the solve (about a minute on seed_sector). A failed or unconverged solve
is reported (status in ``metrics.json`` and ``report.md``) and the evaluation goes on without it.

Output (in ``--out``, default ``results/``; one subfolder per track when there are several):

* ``metrics.json``, ``report.md`` (tables and the plots embedded by relative path);
* ``gg.png``, ``speed.png``, ``racing_line.png``, ``controls.png``, ``gear_rpm.png``,
  ``time_delta.png`` (first episode of every driver; :mod:`f1_env.viz.plots`);
* ``lap_<driver>.mp4``: the first episode, MuJoCo chase camera (:mod:`f1_env.viz.render`), time
  compressed by ``--time-scale`` (sim seconds per video second). ``--no-video`` skips it.

Everything is written to a temporary folder beside ``--out`` and moved into place file by file
(``os.replace``) only once all of it is done, so a failed run leaves ``--out`` as it was (files
of earlier runs that this run does not write again are left alone). Bad
input (unknown policy or track, missing or corrupt model, unwritable ``--out``, bad numbers)
prints one line on stderr and exits with status 2; Ctrl-C (SIGINT) or SIGTERM ends the run
with one line and status 130 / 143, the temporary folder removed.

The keys of ``metrics.json`` are listed in :mod:`f1_env.evaluation.metrics`; the run itself is
:mod:`agents.evaluation`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (the renderer)

from agents.evaluation import (  # noqa: E402, F401  (the script's names, as before)
    BASELINE,
    DEFAULT_OUT,
    DEFAULT_TRACK,
    EvalArgs,
    UsageError,
    console_main,
    main,
    parse_args,
    resolve_policies,
    run,
)
from f1_env.evaluation.metrics import (  # noqa: E402, F401
    add_gaps,
    driver_summary,
    episode_metrics,
    optimal_failure,
    optimal_metrics,
    reference_metrics,
)
from f1_env.evaluation.report import PLOT_FILES, print_summary, report_markdown  # noqa: E402, F401

if __name__ == "__main__":
    console_main()
