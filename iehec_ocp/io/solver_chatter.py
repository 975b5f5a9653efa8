"""CasADi's solver warnings on the command line: captured, counted, one summary line.

CasADi's Python interface writes its warnings (e.g. KINSOL's ``KIN_LINESEARCH_NONCONV`` when a
trim's Newton start fails and the next start is tried) to ``sys.stderr`` as blocks of the form
``CasADi - <time> WARNING("...") [<source file>:<line>]``, several lines each; a residual that
evaluates to NaN during a KINSOL solve adds ``func failed: <source>: Assertion ... failed:`` and its
reason, up to a blank line (and KINSOL's ``The system function failed ...`` after it). A command that
trims many operating points would print hundreds of them, although each failed start is
handled (the next start, or a :class:`~iehec_ocp.analysis.operating_point.TrimError` naming the
residual). :class:`SolverChatter` takes those blocks out of the stream and counts them per
solver; everything else (progress bars, messages) passes through at once. With
``verbose=True`` nothing is captured.
"""

from __future__ import annotations

import re
import sys
from collections import Counter
from typing import TextIO

__all__ = ["SolverChatter"]

_BLOCK_START = "CasADi - "
_BLOCK_END = re.compile(r"\[[^\[\]]*:\d+\]\s*$")  # the source location that closes a CasADi message
_SOLVER = re.compile(r'Module "(\w+)"|(\w+) returned')
_FUNC_FAILED = "func failed: "  # a NaN residual in a SUNDIALS callback (kinsol_interface.cpp), ends at a blank line
_FUNC_FOLLOW_UP = "The system function failed"  # KINSOL's own line after such a failure
_INTERFACE = re.compile(r"/(\w+)_interface\.cpp")
_SUNDIALS_NAMES = {"kinsol": "KINSol", "cvodes": "CVODES", "idas": "IDAS"}


class _FilteredStream:
    """A text stream that diverts CasADi message blocks and passes the rest through."""

    def __init__(self, stream: TextIO, chatter: SolverChatter):
        self._stream = stream
        self._chatter = chatter
        self._pending = ""  # an incomplete line that may start a CasADi block
        self._block: list[str] | None = None
        self._func_block = False  # the open block is a ``func failed`` one (ends at a blank line)
        self._after_func = False  # the last line closed a ``func failed`` block

    def write(self, text: str) -> int:
        """Write ``text``, diverting CasADi message blocks.

        Parameters
        ----------
        text : str
            Text written to the stream.

        Returns
        -------
        int
            The number of characters accepted (all of them).
        """
        if self._after_func and not self._pending and not text.startswith(_FUNC_FOLLOW_UP[:1]):
            self._after_func = False  # no follow-up line: the failure's block is complete
        if (self._block is None and not self._pending and not self._after_func
                and not text.startswith((_BLOCK_START[:1], _FUNC_FAILED[:1]))):
            self._stream.write(text)  # the common case, also tqdm's carriage-return updates
            return len(text)
        data = self._pending + text
        self._pending = ""
        lines = data.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            self._pending = lines.pop()
        for line in lines:
            self._line(line)
        if (self._pending and self._block is None and not _BLOCK_START.startswith(self._pending[:9])
                and not _FUNC_FAILED.startswith(self._pending[:13]) and not self._after_func):
            self._stream.write(self._pending)  # not the start of a block: no reason to hold it
            self._pending = ""
        return len(text)

    def _line(self, line: str) -> None:
        if self._after_func:
            self._after_func = False
            if line.startswith(_FUNC_FOLLOW_UP):
                self._chatter.messages[-1] += line  # part of the failure just recorded
                return
        if self._block is None and line.startswith(_BLOCK_START):
            self._block = []
        elif self._block is None and line.startswith(_FUNC_FAILED):
            self._block, self._func_block = [], True
        if self._block is None:
            self._stream.write(line)
            return
        self._block.append(line)
        if self._func_block and not line.strip():
            self._chatter.record("".join(self._block))
            self._block, self._func_block, self._after_func = None, False, True
        elif not self._func_block and _BLOCK_END.search(line):
            self._chatter.record("".join(self._block))
            self._block = None

    def flush(self) -> None:
        """Flush the underlying stream."""
        self._stream.flush()

    def release(self) -> None:
        """Write out whatever is held back (an unfinished block is not a CasADi message)."""
        held = "".join(self._block or []) + self._pending
        self._block, self._pending, self._func_block, self._after_func = None, "", False, False
        if held:
            self._stream.write(held)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


class SolverChatter:
    """Capture CasADi's warnings on ``sys.stderr`` inside a ``with`` block.

    Parameters
    ----------
    verbose : bool
        Capture nothing (show every message as it comes).

    Attributes
    ----------
    messages : list of str
        The captured message blocks, in order.
    counts : collections.Counter
        Captured messages per solver module (``"KINSol"``, ...).

    Examples
    --------
    >>> with SolverChatter() as chatter:
    ...     pass
    >>> chatter.summary()
    ''
    """

    def __init__(self, verbose: bool = False):
        self.verbose = verbose
        self.messages: list[str] = []
        self.counts: Counter = Counter()
        self._saved: TextIO | None = None
        self._filter: _FilteredStream | None = None

    def record(self, message: str) -> None:
        """Count one captured message block.

        Parameters
        ----------
        message : str
            The whole block, ``CasADi - ... [file:line]`` or ``func failed: ...`` up to its blank line.
        """
        self.messages.append(message)
        m = _SOLVER.search(message)
        if m:
            name = m.group(1) or m.group(2)
        else:
            where = _INTERFACE.search(message)
            name = _SUNDIALS_NAMES.get(where.group(1), where.group(1)) if where else "CasADi"
        self.counts[name] += 1

    def summary(self) -> str:
        """One line naming how many warnings were captured, per solver; empty when none.

        Returns
        -------
        str
            E.g. ``"12 solver warnings captured (KINSol 12); --verbose shows them"``.
        """
        if not self.messages:
            return ""
        per = ", ".join(f"{name} {n}" for name, n in self.counts.most_common())
        return f"{len(self.messages)} solver warnings captured ({per}); --verbose shows them"

    def __enter__(self) -> SolverChatter:
        if not self.verbose:
            self._saved = sys.stderr
            self._filter = _FilteredStream(sys.stderr, self)
            sys.stderr = self._filter
        return self

    def __exit__(self, *exc) -> None:
        if self._filter is not None:
            self._filter.release()
            if sys.stderr is self._filter:
                sys.stderr = self._saved
            self._filter = None
