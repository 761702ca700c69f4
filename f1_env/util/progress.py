"""Progress bars for long work (the optimal-lap solve, evaluation episodes, video frames).

A tqdm bar on stderr while stderr is a terminal (logs and captured output stay clean);
``F1LAP_PROGRESS=1`` shows bars anywhere, ``F1LAP_PROGRESS=0`` never. Without tqdm (it comes
with the ``render``, ``optimal`` and ``train`` extras) the bars are silent no-ops.
"""

from __future__ import annotations

import os
import sys


class _Silent:
    """The part of tqdm's interface the callers use, doing nothing."""

    def update(self, n=1):
        pass

    def set_postfix_str(self, s="", refresh=True):
        pass

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def bar(total: int | None = None, desc: str = "", unit: str = "it"):
    """A progress bar: a context manager with ``update(n)`` and ``set_postfix_str(s)``."""
    setting = os.environ.get("F1LAP_PROGRESS", "").strip()
    if setting == "0":
        return _Silent()
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        return _Silent()
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        leave=False,
        file=sys.stderr,
        dynamic_ncols=True,
        disable=None if setting != "1" else False,
    )


def write(msg: str) -> None:
    """Print a line on stderr without breaking a progress bar that is showing."""
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        print(msg, file=sys.stderr, flush=True)
        return
    tqdm.write(msg, file=sys.stderr)
    sys.stderr.flush()
