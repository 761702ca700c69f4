"""The command-line tools' persistent compilation cache (f1_env.util.jax_cache): where it
lives, how it is turned off, and that a second process loads what the first compiled."""

import os
import subprocess
import sys
import textwrap

from f1_env.util import jax_cache

PROGRAM = textwrap.dedent(
    """
    import sys, time
    from f1_env.util import jax_cache
    print(jax_cache.enable())
    import jax, jax.numpy as jnp
    from jax import monitoring
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # a toy program
    hits = []
    monitoring.register_event_listener(
        lambda name, **kw: hits.append(name) if "cache_hits" in name else None)
    f = jax.jit(lambda x: jnp.sin(jnp.cumsum(jnp.outer(x, x) @ x)).sum())
    f(jnp.arange(64.0)).block_until_ready()
    print(len(hits))
    """
)


def _run(env):
    out = subprocess.run([sys.executable, "-c", PROGRAM], env=env, capture_output=True,
                         text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    folder, hits = out.stdout.split()
    return folder, int(hits)


def test_a_second_process_loads_the_compiled_program(tmp_path):
    env = dict(os.environ, F1LAP_JAX_CACHE=str(tmp_path / "jax"))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    folder, first = _run(env)
    assert folder == str(tmp_path / "jax") and first == 0
    assert any((tmp_path / "jax").iterdir())
    _, second = _run(env)
    assert second >= 1


def test_the_folder_follows_the_cache_root_and_off_turns_it_off(tmp_path, monkeypatch):
    monkeypatch.delenv("F1LAP_JAX_CACHE", raising=False)
    monkeypatch.setenv("F1LAP_CACHE_DIR", str(tmp_path))
    assert jax_cache.default_folder() == tmp_path / "jax"
    monkeypatch.delenv("F1LAP_CACHE_DIR")
    assert jax_cache.default_folder().parts[-3:] == (".cache", "f1lap", "jax")
    env = dict(os.environ, F1LAP_JAX_CACHE="off")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    folder, _ = _run(env)
    assert folder == "None"
