"""What F1Lap keeps between processes (f1_env.util.store, f1_env.envs.programs): the QSS
references and the env's compiled programs come back bit for bit, nothing is compiled again
once they are kept, a damaged entry is computed again, and the store can be turned off."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

from f1_env.envs import programs
from f1_env.reference import qss
from f1_env.track import Track
from f1_env.util import store


@pytest.fixture
def fresh_store(tmp_path, monkeypatch):
    """An empty store folder, and nothing kept in this process's memory."""
    monkeypatch.setenv("F1LAP_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(store.ENV_VAR, raising=False)
    qss._KEPT.clear_memory()
    programs._KEPT.clear_memory()
    yield tmp_path
    qss._KEPT.clear_memory()
    programs._KEPT.clear_memory()


def _track(length_m=900.0):
    corners = [(200.0, 240.0, 300.0, 340.0, 60.0), (500.0, 530.0, 560.0, 600.0, -45.0)]
    return Track.from_corners(corners, length_m, 6.0, False, start_speed_mps=40.0)


def _same(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.asarray(x).dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_reference_is_kept_on_disk_and_given_back_bit_for_bit(fresh_store, monkeypatch):
    track = _track()
    computed = qss.speed_profile(track)
    files = list((fresh_store / "reference").glob("*.pkl"))
    assert len(files) == 1
    qss._KEPT.clear_memory()  # as a new process: from disk only, the program never runs
    monkeypatch.setattr(qss, "_profile", lambda *a, **k: pytest.fail("computed again"))
    kept = qss.speed_profile(track)
    _same(computed, kept)
    assert isinstance(kept.speed_mps, jax.Array) and kept.closed == computed.closed


def test_the_key_follows_what_the_reference_depends_on(fresh_store):
    from f1_env import VehicleParams

    track = _track()
    base = float(qss.speed_profile(track).lap_time_s)
    heavier = VehicleParams().replace(**{"chassis.mass_kg": VehicleParams().chassis.mass_kg + 50})
    slower = float(qss.speed_profile(track, heavier).lap_time_s)
    longer = float(qss.speed_profile(_track(950.0)).lap_time_s)
    assert slower > base and longer > base
    assert len(list((fresh_store / "reference").glob("*.pkl"))) == 3


def test_a_damaged_entry_is_computed_again_and_replaced(fresh_store):
    track = _track()
    computed = qss.speed_profile(track)
    (path,) = (fresh_store / "reference").glob("*.pkl")
    path.write_bytes(b"not a pickle")
    qss._KEPT.clear_memory()
    _same(computed, qss.speed_profile(track))
    qss._KEPT.clear_memory()
    assert store.Store("reference").get(path.stem) is not None  # replaced by a whole entry


def test_the_store_off_keeps_nothing_on_disk(fresh_store, monkeypatch):
    monkeypatch.setenv(store.ENV_VAR, "off")
    qss.speed_profile(_track())
    assert not (fresh_store / "reference").exists()


def test_traced_params_are_never_kept(fresh_store):
    from f1_env import VehicleParams

    track = _track()
    lap = jax.jit(lambda p: qss.speed_profile(track, p).lap_time_s)(VehicleParams())
    assert np.isfinite(float(lap))
    assert not (fresh_store / "reference").exists()


def test_a_kept_executable_that_does_not_run_is_compiled_again():
    calls = []

    def broken(*args):
        raise jax.errors.JaxRuntimeError("NOT_FOUND: Function fusion not found")

    def recompile():
        calls.append(1)
        return lambda x: x + 1

    loaded = programs._Loaded(broken, recompile)
    assert loaded(1) == 2 and loaded(2) == 3 and calls == [1]


def test_a_kept_executable_that_fails_when_its_output_is_read_is_compiled_again():
    """Under JAX's asynchronous CPU dispatch (the batched env's) the call returns at once and
    the failure shows when the output is waited for: the first call waits for it."""
    calls = []

    class Failing:  # an output whose computation failed
        def block_until_ready(self):
            raise jax.errors.JaxRuntimeError("NOT_FOUND: Function broadcast_fusion not found")

    def recompile():
        calls.append(1)
        return lambda x: x + 1

    loaded = programs._Loaded(lambda *args: Failing(), recompile)
    assert loaded(1) == 2 and loaded(2) == 3 and calls == [1]


CHILD = textwrap.dedent(
    """
    import json, sys, types
    import numpy as np
    import gymnasium as gym
    import f1_env
    from f1_env.accel import jaxpr_numba
    from f1_env.envs import programs
    from f1_env.reference import qss
    if sys.argv[2] == "kept":  # no program may be compiled or written, no reference computed
        def refuse(*a, **k):
            raise AssertionError("computed again")
        programs.jax_config = types.SimpleNamespace(enable_compilation_cache=refuse)
        jaxpr_numba.lower = qss._profile = refuse
    out = {}
    for backend in sys.argv[1].split(","):
        env = gym.make("F1LapCommands-v0", track="seed_sector", randomize_start=True,
                       step_backend=backend)
        vec = gym.make_vec("F1Lap-v0", 3, track="seed_sector", randomize_start=True)
        obs, _ = env.reset(seed=5)
        vobs, _ = vec.reset(seed=5)
        rows = [obs.tolist(), vobs.tolist()]
        for k in range(40):
            obs, r, *_ = env.step(np.array([0.1, 0.6, 0.0], np.float32))
            vobs, vr, *_ = vec.step(np.full((3, 3), 0.4, np.float32))
            rows += [obs.tolist(), r, vobs.tolist(), vr.tolist()]
        out[backend] = [env.unwrapped.step_backend, rows]
    print(json.dumps(out))
    """
)


def _child(env, backends, mode):
    res = subprocess.run([sys.executable, "-c", CHILD, backends, mode], env=env,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_new_process_loads_the_env_programs_and_steps_bit_for_bit(tmp_path):
    """Two processes make the same envs into an empty store at once (both write the same
    entries); a third loads everything, compiles nothing, and steps exactly as they did. The
    Numba kernels' machine code comes from the suite's Numba cache."""
    env = dict(os.environ, F1LAP_CACHE_DIR=str(tmp_path))
    env.pop(store.ENV_VAR, None)
    procs = [
        subprocess.Popen([sys.executable, "-c", CHILD, "numba,xla", "fill"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]  # fmt: skip
    filled = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=900)
        assert p.returncode == 0, stderr[-3000:]
        filled.append(json.loads(stdout.strip().splitlines()[-1]))
    kept = _child(env, "numba,xla", "kept")
    assert filled[0] == filled[1] == kept
    assert [kept[b][0] for b in ("numba", "xla")] == ["numba", "xla"]


def test_auto_steps_with_xla_until_the_kernel_is_built_then_switches_at_a_reset(monkeypatch):
    """A kernel that another process is still building: the env steps with XLA meanwhile,
    takes the kernel at the first reset after it is ready, and then steps exactly as an env
    that had it from the start."""
    import gymnasium as gym

    from f1_env.accel import kernels

    state = {"built": None}
    monkeypatch.setattr(kernels, "is_built", lambda program: False)
    monkeypatch.setattr(kernels, "build_elsewhere", lambda program: lambda: state["built"])
    env = gym.make("F1Lap-v0").unwrapped
    assert env.step_backend == "xla" and env._building is not None
    action = np.array([0.05, 0.7, 0.0], np.float32)
    env.reset(seed=1)
    env.step(action)
    env.reset(seed=1)
    assert env.step_backend == "xla"  # still building
    state["built"] = True
    obs, _ = env.reset(seed=2)
    assert env.step_backend == "numba" and env._building is None
    ref = gym.make("F1Lap-v0", step_backend="numba").unwrapped
    want, _ = ref.reset(seed=2)
    np.testing.assert_array_equal(obs, want)
    for _ in range(30):
        np.testing.assert_array_equal(env.step(action)[0], ref.step(action)[0])


def test_a_build_that_fails_keeps_xla(monkeypatch):
    import gymnasium as gym

    from f1_env.accel import kernels

    monkeypatch.setattr(kernels, "is_built", lambda program: False)
    monkeypatch.setattr(kernels, "build_elsewhere", lambda program: lambda: False)
    env = gym.make("F1Lap-v0").unwrapped
    env.reset(seed=0)
    assert env.step_backend == "xla" and env._building is None
    assert env.wait_for_kernel(timeout_s=1.0) == "xla"


def test_a_kernel_built_in_another_process_is_loaded(tmp_path, monkeypatch):
    """build_elsewhere compiles a small program in a background process into the kernel
    folder; this process then loads its machine code, and the lock is gone."""
    from f1_env.accel import jaxpr_numba, kernels

    monkeypatch.setenv(kernels.CACHE_ENV_VAR, str(tmp_path))
    monkeypatch.setattr(kernels, "_BUILDS", {})
    fn = lambda x: jax.numpy.sin(x) * 2.0 + x[::-1]
    x = np.linspace(-1.0, 1.0, 7).astype(np.float32)
    program = jaxpr_numba.lower(fn, x)
    assert not kernels.is_built(program)
    poll = kernels.build_elsewhere(program)
    assert kernels.build_elsewhere(program) is poll  # one build per program
    for _ in range(1200):
        if poll() is not None:
            break
        import time

        time.sleep(0.1)
    assert poll() is True and kernels.is_built(program)
    assert not list(tmp_path.glob("*.lock"))
    np.testing.assert_allclose(kernels.compiled(program)(x), np.asarray(fn(x)), rtol=1e-6)
