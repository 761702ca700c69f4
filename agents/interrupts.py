"""SIGINT and SIGTERM as exceptions that end a run even when a garbage-collector callback
swallows them.

Python discards an exception raised while a garbage-collector callback runs (JAX registers
one): a signal handled just then would let a long run go on. Inside :func:`signals_raised`
each signal is recorded as well as raised, and :func:`raise_if_signalled`, called where the
run can stop (between training updates, before results are written), raises it again.
Python's report of the lost exception ("Exception ignored in ...", with a traceback) is
silenced, since the run raises it itself; other unraisable exceptions are reported as usual.
"""

from __future__ import annotations

import contextlib
import signal
import sys


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every ``finally`` runs and no
    ``except Exception`` swallows it."""


SIGNALLED: list[int] = []  # the SIGINTs and SIGTERMs received inside signals_raised()


def on_signal(signum, frame):
    """The handler: record the signal, raise KeyboardInterrupt (SIGINT) or Terminated."""
    SIGNALLED.append(signum)
    raise KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def raise_if_signalled() -> None:
    """Raise for a signal whose exception was lost."""
    if SIGNALLED:
        raise KeyboardInterrupt() if SIGNALLED[0] == signal.SIGINT else Terminated()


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
