"""The README runs as written: its Python snippets, the scripts its shell blocks call, its links.

Each ```python block runs in a fresh interpreter from the repository root; each script named in
a ```bash block exists, and each Python script among them answers ``--help``. Every relative
link in README.md and docs/*.md points to a file of the repository. Blocks in other languages
(text, yaml) are not run.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from f1_env.util import jax_cache

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
MAX_README_LINES = 350
SNIPPET_TIMEOUT_S = 120
HELP_TIMEOUT_S = 120

_FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)
# [text](target) and ![alt](target); the target ends at whitespace or ")"
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_SCRIPT_SUFFIXES = (".py", ".sh")


def code_blocks(path: Path, language: str) -> list[str]:
    """The bodies of the fenced blocks of ``language`` in ``path``, in order."""
    text = path.read_text(encoding="utf-8")
    return [body for lang, body in _FENCE.findall(text) if lang == language]


def _without_code(text: str) -> str:
    """``text`` with fenced blocks and inline code removed (links inside them are not links)."""
    text = _FENCE.sub("", text)
    return re.sub(r"`[^`\n]*`", "", text)


def relative_links(path: Path) -> list[str]:
    """The link targets in ``path`` that name a file of the repository (no URL, no pure anchor)."""
    targets = _LINK.findall(_without_code(path.read_text(encoding="utf-8")))
    return [
        t
        for t in targets
        if not re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", t) and not t.startswith("#")
    ]


def _commands(block: str) -> list[list[str]]:
    """The shell commands of a bash block: continuation lines joined, comments dropped, split
    on ``&&``, ``;`` and ``|``."""
    joined = re.sub(r"\\\n", " ", block)
    commands = []
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        current: list[str] = []
        for word in words + ["&&"]:
            if word in ("&&", "||", ";", "|"):
                if current:
                    commands.append(current)
                current = []
            else:
                current.append(word)
    return commands


def scripts_called(block: str) -> list[str]:
    """The repository's scripts a bash block calls: ``./setup.sh``, ``python train.py ...``,
    ``python -m agents.ship ...`` (as ``-m agents.ship``); tools of the virtualenv and installed
    modules (``-m pytest``) are not the repository's."""
    found = []
    for words in _commands(block):
        for i, word in enumerate(words):
            if word == "-m" and i + 1 < len(words):
                module = words[i + 1]
                top = module.split(".")[0]
                if (ROOT / top).is_dir() or (ROOT / f"{top}.py").is_file():
                    found.append(f"-m {module}")
                break
            if word.endswith(_SCRIPT_SUFFIXES) and not word.startswith("-"):
                found.append(word.removeprefix("./"))
                break
    return found


def _snippet_env() -> dict[str, str]:
    env = dict(os.environ)
    env["MUJOCO_GL"] = "egl"
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    # JAX's persistent compilation cache, read from the environment: a snippet runs as written
    # and still compiles its programs once per machine (the suite's cache, tests/conftest.py).
    folder = env.get("F1LAP_JAX_CACHE", "")
    if folder and folder.lower() not in ("0", "off", "no", "false", "none"):
        env.setdefault("JAX_COMPILATION_CACHE_DIR", folder)
        env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
        # With a size limit, as every other process of the suite opens the folder: JAX then
        # writes each entry's access time beside it under a file lock. A process without the
        # limit writes entries without them, and the others' evictions then fail to read them.
        env.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(jax_cache.MAX_SIZE_BYTES))
    return env


PYTHON_BLOCKS = code_blocks(README, "python")
BASH_BLOCKS = code_blocks(README, "bash")
SCRIPTS = sorted({s for block in BASH_BLOCKS for s in scripts_called(block)})


def test_readme_has_code():
    assert PYTHON_BLOCKS, "README.md has no ```python block"
    assert "evaluate.py" in SCRIPTS and "train.py" in SCRIPTS and "setup.sh" in SCRIPTS


@pytest.mark.parametrize("index", range(len(PYTHON_BLOCKS)))
def test_python_snippet_runs(index):
    code = PYTHON_BLOCKS[index]
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code],
            cwd=ROOT,
            env=_snippet_env(),
            capture_output=True,
            text=True,
            timeout=SNIPPET_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"README python block {index} ran past {SNIPPET_TIMEOUT_S} s:\n{code}\n{exc}")
    assert proc.returncode == 0, (
        f"README python block {index} exited {proc.returncode}:\n{code}\n--- stderr ---\n"
        f"{proc.stderr}"
    )


@pytest.mark.parametrize("script", SCRIPTS)
def test_bash_script_exists(script):
    if script.startswith("-m "):
        module = script.removeprefix("-m ")
        path = ROOT / (module.replace(".", "/") + ".py")
        argv = ["-m", module]
    else:
        path = ROOT / script
        argv = [script]
    assert path.is_file(), f"README's shell blocks call {script}, which is not in the repository"
    if script.endswith(".sh"):
        return
    proc = subprocess.run(
        [sys.executable, *argv, "--help"],
        cwd=ROOT,
        env=_snippet_env(),
        capture_output=True,
        text=True,
        timeout=HELP_TIMEOUT_S,
    )
    assert proc.returncode == 0, f"python {script} --help exited {proc.returncode}:\n{proc.stderr}"


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = []
    for target in relative_links(page):
        file_part = target.split("#", 1)[0]
        if not (page.parent / file_part).resolve().exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"


def test_readme_length():
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines (at most {MAX_README_LINES})"
