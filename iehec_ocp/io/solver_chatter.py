"""CasADi's solver warnings on the command line: captured, counted, one summary line.

CasADi's Python interface writes its warnings (e.g. KINSOL's ``KIN_LINESEARCH_NONCONV`` when a
trim's Newton start fails and the next start is tried) to ``sys.stderr`` as blocks of the form
``CasADi - <time> WARNING("...") [<source file>:<line>]``, several lines each. A command that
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


class _FilteredStream:
    """A text stream that diverts CasADi message blocks and passes the rest through."""

    def __init__(self, stream: TextIO, chatter: SolverChatter):
        self._stream = stream
        self._chatter = chatter
        self._pending = ""  # an incomplete line that may start a CasADi block
        self._block: list[str] | None = None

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
        if self._block is None and not self._pending and not text.startswith(_BLOCK_START[:1]):
            self._stream.write(text)  # the common case, also tqdm's carriage-return updates
            return len(text)
        data = self._pending + text
        self._pending = ""
        lines = data.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            self._pending = lines.pop()
        for line in lines:
            self._line(line)
        if self._pending and self._block is None and not _BLOCK_START.startswith(self._pending[:9]):
            self._stream.write(self._pending)  # not the start of a block: no reason to hold it
            self._pending = ""
        return len(text)

    def _line(self, line: str) -> None:
        if self._block is None and line.startswith(_BLOCK_START):
            self._block = []
        if self._block is None:
            self._stream.write(line)
            return
        self._block.append(line)
        if _BLOCK_END.search(line):
            self._chatter.record("".join(self._block))
            self._block = None

    def flush(self) -> None:
        """Flush the underlying stream."""
        self._stream.flush()

    def release(self) -> None:
        """Write out whatever is held back (an unfinished block is not a CasADi message)."""
        held = "".join(self._block or []) + self._pending
        self._block, self._pending = None, ""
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
            The whole block, ``CasADi - ... [file:line]``.
        """
        self.messages.append(message)
        m = _SOLVER.search(message)
        self.counts[(m.group(1) or m.group(2)) if m else "CasADi"] += 1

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
