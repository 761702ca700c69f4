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


def test_entries_written_without_the_size_limit_do_not_break_later_writes(tmp_path):
    """A process that opened the folder with JAX's JAX_COMPILATION_CACHE_DIR alone writes its
    entries without access times; a later process of the tools still writes its own."""
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax"))
    env.pop("F1LAP_JAX_CACHE", None)
    other = PROGRAM.replace("print(jax_cache.enable())", "print('-')")
    out = subprocess.run([sys.executable, "-c", other], env=env, capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    entries = lambda suffix: sorted((tmp_path / "jax").glob(f"*{suffix}"))
    before = entries("-cache")
    assert before and not entries("-atime")  # entries without access times
    env = dict(os.environ, F1LAP_JAX_CACHE=str(tmp_path / "jax"))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", PROGRAM.replace("64.0", "65.0")], env=env,
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Error writing persistent compilation cache" not in out.stderr, out.stderr[-2000:]
    after = entries("-cache")
    assert len(after) > len(before)  # this process's program was written
    assert [p.name[:-6] for p in after] == [p.name[:-6] for p in entries("-atime")]
