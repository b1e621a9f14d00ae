"""Ctrl-C through CasADi: a SIGINT handler that notes each interrupt before it raises.

CasADi runs Python's signal handlers inside its own loops (CVODES' right-hand side, IPOPT's
callbacks) and turns the KeyboardInterrupt they raise into an error of its own: an integrator
failure (``CV_RHSFUNC_FAIL``), a NotImplementedError of its argument conversion, or an IPOPT
run that just stops. :func:`noted` installs a handler that does what the handler it replaces
does (by default: raise KeyboardInterrupt) and counts the KeyboardInterrupts it raised (a
handler that defers the interrupt, as a study's does between cases, raises none);
:func:`pending` and :func:`check` tell an interrupt that CasADi swallowed from a real failure.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

_noted = 0  # KeyboardInterrupts raised by SIGINT handlers
_raised = 0  # of which re-raised by check()


def count() -> int:
    """KeyboardInterrupts that SIGINTs raised so far in this process (within :func:`noted`)."""
    return _noted


def pending() -> bool:
    """Whether an interrupt was noted that :func:`check` has not raised again yet."""
    return _noted > _raised


def check() -> None:
    """Raise KeyboardInterrupt again for a noted interrupt that CasADi may have swallowed (once each)."""
    global _raised
    if _noted > _raised:
        _raised = _noted
        raise KeyboardInterrupt


def _handler_of(previous):
    def handler(signum, frame):
        global _noted
        try:
            previous(signum, frame)
        except KeyboardInterrupt:
            _noted += 1
            raise

    handler.notes_interrupts = True
    return handler


@contextlib.contextmanager
def noted() -> Iterator[None]:
    """Note the interrupts of SIGINTs within this block (in the main thread, where Python runs signal handlers,
    and where SIGINT has a Python handler: an ignored SIGINT stays ignored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous) or getattr(previous, "notes_interrupts", False):
        yield
        return
    global _raised
    signal.signal(signal.SIGINT, _handler_of(previous))
    try:
        yield
    except KeyboardInterrupt:
        _raised = _noted  # it came through: nothing was swallowed
        raise
    finally:
        signal.signal(signal.SIGINT, previous)
