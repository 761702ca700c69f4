"""The package's layers: light imports, registration without Gymnasium, no old module paths.

The import directions themselves are checked by import-linter (``lint-imports``, the contracts
in pyproject.toml), which ``.ci/run`` runs before the tests.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

# Gymnasium is imported by ``import f1_env`` itself (it registers the ids), nothing heavier.
HEAVY = ("stable_baselines3", "torch", "matplotlib", "mujoco", "casadi", "gymnax")


def _loaded_after(code: str) -> list[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "code",
    [
        "import f1_env",
        "import f1_env.physics.dynamics, f1_env.physics.params",
        "import f1_env.track.builtin, f1_env.track.data, f1_env.reference.qss",
        "from f1_env import VehicleParams, Track, qss, tracks",
    ],
)
def test_the_lower_layers_load_no_sb3_torch_or_renderer(code):
    loaded = _loaded_after(code)
    assert not [m for m in HEAVY if m in loaded]


def test_import_f1_env_registers_every_id_and_loads_no_env_module():
    code = (
        "import f1_env, sys, gymnasium\n"
        "ids = ['F1Lap-v0', 'F1LapCommands-v0', 'F1LapScaledSteer-v0', 'F1LapOneFoot-v0']\n"
        "assert all(i in gymnasium.registry for i in ids)\n"
        "assert 'f1_env.envs.gym_env' not in sys.modules and 'jax' not in sys.modules\n"
        "print(gymnasium.registry['F1Lap-v0'].entry_point)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip().splitlines()[-1] == "f1_env.envs.gym_env:F1LapEnv"


def test_import_f1_env_registers_the_env_when_gymnasium_comes_first():
    code = "import gymnasium, f1_env\nprint('F1Lap-v0' in gymnasium.registry)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip().splitlines()[-1] == "True"


OLD_PATHS = (
    "params", "tyre", "powertrain", "dynamics", "trackdata", "tracks", "qss", "sensitivity",
    "core", "rollout", "simulate", "env", "sb3", "optimal", "render", "plots", "atomic",
    "progress",
)  # fmt: skip
MOVED_TO_ACCEL = ("jaxpr_numba", "_numba_ops", "few_kernels", "fusion")  # f1_env.accel's now


@pytest.mark.parametrize("old", [*OLD_PATHS, *(f"util.{m}" for m in MOVED_TO_ACCEL)])
def test_the_flat_module_paths_of_the_old_layout_do_not_import(old):
    import f1_env  # noqa: F401  (the package itself imports, and installs no finder)

    assert importlib.util.find_spec(f"f1_env.{old}") is None
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(f"f1_env.{old}")


def test_there_is_no_alias_import_hook():
    import f1_env

    assert not (Path(f1_env.__file__).parent / "_aliases.py").exists()
    assert "f1_env._aliases" not in sys.modules
    assert not [f for f in sys.meta_path if type(f).__module__.startswith("f1_env")]
    with pytest.raises(ModuleNotFoundError):
        import f1_env.qss  # noqa: F401


def test_tracks_and_qss_are_attributes_naming_the_real_modules():
    import f1_env
    import f1_env.reference.qss
    import f1_env.track.builtin

    assert f1_env.tracks is f1_env.track.builtin
    assert f1_env.qss is f1_env.reference.qss
    assert callable(f1_env.tracks.circuit_names) and f1_env.tracks.circuit_names()
    assert {"tracks", "qss"} <= set(dir(f1_env)) and {"tracks", "qss"} <= set(f1_env.__all__)


def test_the_top_level_names_still_resolve():
    import agents
    import f1_env
    from f1_env.envs.gym_env import F1LapEnv
    from f1_env.physics.params import VehicleParams
    from f1_env.track.geometry import Track

    assert f1_env.VehicleParams is VehicleParams and f1_env.Track is Track
    assert f1_env.F1LapEnv is F1LapEnv and f1_env.track.Track is Track
    assert callable(f1_env.simulate_lap) and callable(f1_env.register_envs)
    assert agents.QSSDriver.__module__ == "f1_env.envs.qss_driver"
    with pytest.raises(AttributeError):
        f1_env.no_such_name  # noqa: B018


def _async_dispatch_after(code: str, env_value: str | None, lines: int = 1):
    """(returncode, last ``lines`` lines of output) of ``code`` then a print of JAX's CPU
    async-dispatch option, in a fresh interpreter with ``F1LAP_CPU_ASYNC_DISPATCH`` set to
    ``env_value``."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "F1LAP_CPU_ASYNC_DISPATCH"}
    if env_value is not None:
        env["F1LAP_CPU_ASYNC_DISPATCH"] = env_value
    probe = f"{code}\nimport jax\nprint(jax.config.values['jax_cpu_enable_async_dispatch'])"
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env
    )
    return out.returncode, "\n".join((out.stdout + out.stderr).strip().splitlines()[-lines:])


_CONFIG_PROBE = """
import json, jax
def values():
    return {k: repr(v) for k, v in jax.config.values.items()}
before = values()
import f1_env, f1_env.physics.dynamics, f1_env.envs.core
from jax._src import xla_bridge
print(json.dumps([before, values(), xla_bridge.backends_are_initialized()]))
"""


def test_importing_f1_env_changes_no_jax_setting():
    import os

    env = {k: v for k, v in os.environ.items() if k != "F1LAP_CPU_ASYNC_DISPATCH"}
    out = subprocess.run(
        [sys.executable, "-c", _CONFIG_PROBE], capture_output=True, text=True, timeout=120, env=env
    )
    assert out.returncode == 0, out.stderr
    before, after, started = json.loads(out.stdout.strip().splitlines()[-1])
    assert "jax_cpu_enable_async_dispatch" in before and after == before
    assert not started  # nor starts JAX's backend, whose options are read when it starts


_MAKE_ENV = "from f1_env.envs.gym_env import F1LapEnv\nF1LapEnv(step_backend='xla')"


def test_the_single_env_runs_cpu_computations_inline_unless_asked_not_to():
    # The lower layers leave JAX's default, the env then turns it off: one interpreter.
    lower = (
        "import f1_env.physics, f1_env.track, jax\n"
        "print('lower', jax.config.values['jax_cpu_enable_async_dispatch'])\n"
    )
    code, line = _async_dispatch_after(lower + _MAKE_ENV, None, lines=2)
    assert (code, line) == (0, "lower True\nFalse")
    assert _async_dispatch_after(_MAKE_ENV, "1") == (0, "True")
    run_inline = "from f1_env.util import jax_runtime\njax_runtime.run_inline()"
    assert _async_dispatch_after(run_inline, "0") == (0, "False")
    started = "import jax\njax.numpy.zeros(1).block_until_ready()\n" + run_inline
    assert _async_dispatch_after(started, None) == (0, "True")  # too late: left as it is


def test_a_bad_async_dispatch_setting_is_named():
    code, line = _async_dispatch_after(_MAKE_ENV, "sometimes")
    assert code != 0
    assert line.startswith("ValueError: F1LAP_CPU_ASYNC_DISPATCH must be one of") and (
        "'sometimes'" in line
    )
