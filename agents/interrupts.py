"""SIGINT and SIGTERM as exceptions that end a run even when a garbage-collector callback
swallows them, or, inside :func:`deferred`, as requests that a run takes at its next safe
point.

Python discards an exception raised while a garbage-collector callback runs (JAX registers
one): a signal handled just then would let a long run go on. Inside :func:`signals_raised`
each signal is recorded as well as raised, and :func:`raise_if_signalled`, called where the
run can stop (between training updates, before results are written), raises it again.
Python's report of the lost exception ("Exception ignored in ...", with a traceback) is
silenced, since the run raises it itself; other unraisable exceptions are reported as usual.

Inside :func:`deferred` (a JAX run: its training step is jitted with its input state
donated, so an exception raised while it runs would leave no state to save) the first
signal is only recorded, and the run asks :func:`pending` between steps; a second signal
ends the process at once (the system's default action: no Python code runs), with the
signal's own status.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every ``finally`` runs and no
    ``except Exception`` swallows it."""


SIGNALLED: list[int] = []  # the SIGINTs and SIGTERMs received inside signals_raised()
DEFERRING: list[bool] = []  # non-empty inside deferred()
DEFERRED_NOTICE = (
    b"stopping after the current training step and saving the run; "
    b"signal again to stop at once, unsaved\n"
)


def _exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def on_signal(signum, frame):
    """The handler: record the signal; raise KeyboardInterrupt (SIGINT) or Terminated, or
    inside :func:`deferred` announce the stop and hand both signals back to the system's
    default action, so that a second one ends the process whatever it is doing."""
    SIGNALLED.append(signum)
    if not DEFERRING:
        raise _exception(signum)
    if len(SIGNALLED) > 1:  # a second signal before this handler ran for the first
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is on_signal:
            signal.signal(sig, signal.SIG_DFL)
    try:  # not print(): the handler may run inside a print of the main thread
        os.write(sys.stderr.fileno(), DEFERRED_NOTICE)
    except (AttributeError, OSError, ValueError):  # no standard error to write to
        pass


def pending() -> BaseException | None:
    """The exception of the first signal received (KeyboardInterrupt or Terminated), or
    None."""
    return _exception(SIGNALLED[0]) if SIGNALLED else None


def raise_if_signalled() -> None:
    """Raise for a signal whose exception was lost."""
    if SIGNALLED:
        raise _exception(SIGNALLED[0])


def quiet_lost_signal(unraisable) -> None:
    """``sys.unraisablehook`` inside :func:`signals_raised`: a lost KeyboardInterrupt or
    Terminated of a signal that came is not reported; anything else is."""
    if SIGNALLED and isinstance(unraisable.exc_value, (KeyboardInterrupt, Terminated)):
        return
    sys.__unraisablehook__(unraisable)


@contextlib.contextmanager
def signals_raised():
    """SIGTERM, and SIGINT unless it is ignored (a run started in the background), handled
    by :func:`on_signal` inside the block; the previous handlers afterwards."""
    SIGNALLED.clear()
    previous_hook, sys.unraisablehook = sys.unraisablehook, quiet_lost_signal
    previous_term = signal.signal(signal.SIGTERM, on_signal)
    previous_int = signal.getsignal(signal.SIGINT)
    if previous_int is signal.default_int_handler:
        signal.signal(signal.SIGINT, on_signal)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous_term)
        if previous_int is signal.default_int_handler:
            signal.signal(signal.SIGINT, previous_int)
        sys.unraisablehook = previous_hook
        SIGNALLED.clear()  # taken: a later run in this process starts unsignalled


@contextlib.contextmanager
def deferred():
    """Inside the block a first SIGINT or SIGTERM handled by :func:`on_signal` is recorded
    for :func:`pending` instead of raised; a second ends the process at once."""
    DEFERRING.append(True)
    try:
        yield
    finally:
        DEFERRING.pop()
