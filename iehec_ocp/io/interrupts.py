"""Ctrl-C (SIGINT) told apart from a failure, also where CasADi swallows it.

Python raises :class:`KeyboardInterrupt` at the next bytecode after a SIGINT.  Inside a CasADi
call (a CVODES integration, an IPOPT solve) CasADi's own check sees it first: it prints
``"rhs failed: KeyboardInterrupt"`` and the call fails with an ordinary ``RuntimeError``
(``CV_RHSFUNC_FAIL``) or a solver status, which would read as a failed run.  While
:func:`watch_interrupts` is active, every SIGINT is counted, so that the code catching that error
can ask :attr:`InterruptWatch.triggered` and raise :class:`Interrupted` instead; CasADi's echo of
the interrupt on ``sys.stderr`` is dropped.

Worker processes call :func:`quiet_worker_interrupts` (a pool initializer): a Ctrl-C at the terminal
reaches every process of the group, and a worker then ends at once without the traceback each
would print; the parent alone reports the interrupt.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any, TextIO

__all__ = ["Interrupted", "InterruptWatch", "watch_interrupts", "quiet_worker_interrupts", "raise_if_interrupted"]


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with where the run was.

    Parameters
    ----------
    at : float, optional
        Simulated time [s] of the interval being integrated when the interrupt came.
    """

    def __init__(self, at: float | None = None):
        super().__init__("interrupted" + (f" at t = {at:.6g} s" if at is not None else ""))
        self.at = at


_count = 0  # SIGINTs received while a watch was installed
_depth = 0  # nested watches (the outermost installs the handler)
_previous: Any = None


def _handler(signum: int, frame: Any) -> None:
    global _count
    _count += 1
    if callable(_previous) and _previous is not signal.default_int_handler:
        _previous(signum, frame)
    raise KeyboardInterrupt


class _QuietStderr:
    """``sys.stderr`` without CasADi's ``"rhs failed: KeyboardInterrupt"`` lines after an interrupt.

    CasADi writes such a line in pieces; after a SIGINT the text is held until its line is complete,
    and a line naming ``KeyboardInterrupt`` is dropped.
    """

    def __init__(self, stream: TextIO, start: int):
        self._stream, self._start, self._held = stream, start, ""

    def write(self, text: str) -> int:
        if _count <= self._start and not self._held:
            return self._stream.write(text)
        self._held += text
        while "\n" in self._held:
            line, self._held = self._held.split("\n", 1)
            if "KeyboardInterrupt" not in line:
                self._stream.write(line + "\n")
        return len(text)

    def release(self) -> TextIO:
        """Write what is held (unless it names the interrupt); return the wrapped stream."""
        if self._held and "KeyboardInterrupt" not in self._held:
            self._stream.write(self._held)
        self._held = ""
        return self._stream

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


class InterruptWatch:
    """Context manager of :func:`watch_interrupts`; :attr:`triggered` after a SIGINT in the block."""

    def __init__(self) -> None:
        self._start = 0
        self._installed = False
        self._stderr: Any = None

    @property
    def triggered(self) -> bool:
        """Whether a SIGINT came since the block started."""
        return _count > self._start

    def __enter__(self) -> InterruptWatch:
        global _depth, _previous
        self._start = _count
        if threading.current_thread() is not threading.main_thread():
            return self
        current = signal.getsignal(signal.SIGINT)
        if current in (signal.SIG_IGN, None):  # interrupts ignored (a background job): keep it so
            return self
        if _depth == 0:
            _previous = current
            signal.signal(signal.SIGINT, _handler)
        _depth += 1
        self._installed = True
        self._stderr = sys.stderr
        sys.stderr = _QuietStderr(self._stderr, self._start)
        return self

    def __exit__(self, *exc: object) -> None:
        global _depth, _previous
        if not self._installed:
            return
        if isinstance(sys.stderr, _QuietStderr):
            sys.stderr.release()
            sys.stderr = self._stderr
        _depth -= 1
        if _depth == 0:
            signal.signal(signal.SIGINT, _previous if _previous is not None else signal.default_int_handler)
            _previous = None


def watch_interrupts() -> InterruptWatch:
    """Count SIGINTs while the ``with`` block runs (main thread only; nestable).

    The handler still raises :class:`KeyboardInterrupt` as Python's default one does (after calling
    a handler of the caller's, if any).  Where SIGINT is ignored, or off the main thread, nothing is
    installed and :attr:`InterruptWatch.triggered` stays False.

    Returns
    -------
    InterruptWatch
        A context manager whose ``triggered`` attribute tells whether a SIGINT arrived in the block.

    Examples
    --------
    >>> with watch_interrupts() as watch:  # doctest: +SKIP
    ...     try:
    ...         integrator()
    ...     except RuntimeError:
    ...         if watch.triggered:
    ...             raise Interrupted(at=t) from None
    ...         raise
    """
    return InterruptWatch()


def raise_if_interrupted(watch: InterruptWatch, at: float | None = None) -> None:
    """Raise :class:`Interrupted` if ``watch`` saw a SIGINT (after a call CasADi may have stopped quietly).

    Parameters
    ----------
    watch : InterruptWatch
        The watch of the enclosing :func:`watch_interrupts` block.
    at : float, optional
        Simulated time [s] of the interval being integrated, named in the exception's message.
    """
    if watch.triggered:
        raise Interrupted(at)


def _exit_now(signum: int, frame: Any) -> None:
    os._exit(128 + signum)


def quiet_worker_interrupts() -> None:
    """In a worker process: end at once and silently on SIGINT (initializer of the process pools).

    The parent sees the worker gone (or terminates it) and reports the interrupt itself.
    """
    signal.signal(signal.SIGINT, _exit_now)
