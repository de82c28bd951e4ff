"""Minimal, dependency-free progress reporting for long offline work.

A :class:`Progress` reporter prints one status line per update, e.g.::

    [ 3/9] snapshots  33% | elapsed 12.3 s | eta 24.6 s | 100 krpm, Λ=25

On a TTY the line is redrawn in place (carriage return); on any other stream
(CI logs, files, :class:`io.StringIO`) every report is a plain newline-terminated
line so that progress remains visible in captured logs. Reports are throttled
to at most one per ``min_interval`` seconds, except that the first and the
final (``count == total``) states are always written.

:class:`NullProgress` has the same interface and writes nothing.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import IO, Self

__all__ = ["NullProgress", "Progress", "format_duration", "progress_from_flag"]


def format_duration(seconds: float) -> str:
    """Format a duration for a progress line.

    Parameters
    ----------
    seconds : float
        Duration in seconds (negative values are clipped to zero).

    Returns
    -------
    str
        ``"12.3 s"`` below one minute, ``"4 min 05 s"`` below one hour,
        ``"2 h 03 min"`` otherwise.
    """
    seconds = max(0.0, float(seconds))
    if seconds < 60.0:
        return f"{seconds:.1f} s"
    total = round(seconds)
    if total < 3600:
        minutes, secs = divmod(total, 60)
        return f"{minutes} min {secs:02d} s"
    hours, rest = divmod(total, 3600)
    return f"{hours} h {rest // 60:02d} min"


def _is_tty(stream: IO[str]) -> bool:
    isatty = getattr(stream, "isatty", None)
    if isatty is None:
        return False
    try:
        return bool(isatty())
    except (ValueError, OSError):  # closed or detached stream
        return False


class Progress:
    """Progress reporter for a known (or unknown) number of work items.

    Parameters
    ----------
    total : int or None
        Expected number of items. ``None`` means unknown: percentage and ETA
        are then omitted.
    description : str, optional
        Short label printed after the counter, e.g. ``"snapshots"``.
    stream : text stream, optional
        Destination; ``None`` (default) means ``sys.stderr`` at construction
        time (so that redirected/captured ``stderr`` is honoured).
    enabled : bool, optional
        If ``False`` nothing is written (counting still happens).
    min_interval : float, optional
        Minimum number of seconds between two written reports. The first
        update and the final state are always written.
    clock : callable, optional
        Monotonic clock returning seconds; injectable for tests.

    Notes
    -----
    Use as a context manager; leaving the block finishes the line (on a TTY)
    and makes sure the last state has been reported. ``update`` is guarded by
    a lock, so it may be called from several threads.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> with Progress(2, "snapshots", stream=out, min_interval=0.0) as p:
    ...     p.update(message="100 krpm")
    ...     p.update()
    >>> out.getvalue().splitlines()[-1].startswith("[2/2] snapshots 100%")
    True
    """

    def __init__(
        self,
        total: int | None,
        description: str = "",
        stream: IO[str] | None = None,
        enabled: bool = True,
        min_interval: float = 0.5,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if total is not None:
            if isinstance(total, bool) or not isinstance(total, int) or total < 0:
                raise ValueError(f"total must be a non-negative integer or None; got {total!r}")
        if min_interval < 0:
            raise ValueError(f"min_interval must be >= 0; got {min_interval!r}")
        self.total = total
        self.description = description
        self.stream: IO[str] = sys.stderr if stream is None else stream
        self.enabled = bool(enabled)
        self.min_interval = float(min_interval)
        self.count = 0
        self.message = ""
        self._clock = clock
        self._start = clock()
        self._last_write: float | None = None
        self._written_count: int | None = None
        self._last_len = 0
        self._closed = False
        self._tty = self.enabled and _is_tty(self.stream)
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ API
    @property
    def elapsed(self) -> float:
        """Seconds since construction."""
        return self._clock() - self._start

    def update(self, n: int = 1, message: str = "") -> None:
        """Record ``n`` more finished items and report if due.

        Parameters
        ----------
        n : int, optional
            Number of items just finished (default 1).
        message : str, optional
            Free text appended to the line, e.g. ``"100 krpm, Λ=25"``. An empty
            string keeps the previous message.
        """
        with self._lock:
            self.count += n
            if message:
                self.message = message
            if not self.enabled or self._closed:
                return
            now = self._clock()
            done = self.total is not None and self.count >= self.total
            due = self._last_write is None or (now - self._last_write) >= self.min_interval
            if done or due:
                self._write(now)

    def close(self) -> None:
        """Write the final state (if not yet written) and end the line on a TTY."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if not self.enabled:
                return
            if self._written_count != self.count:
                self._write(self._clock())
            if self._tty and self._last_write is not None:
                self.stream.write("\n")
                self._flush()

    def format_line(self, now: float | None = None) -> str:
        """Return the status line for the current state (without line ending).

        Parameters
        ----------
        now : float, optional
            Clock reading to use; defaults to the current clock.

        Returns
        -------
        str
            E.g. ``"[ 3/9] snapshots  33% | elapsed 12.3 s | eta 24.6 s | 100 krpm"``.
        """
        elapsed = (self._clock() if now is None else now) - self._start
        head = f"[{self.count}]" if self.total is None else self._counter()
        if self.description:
            head = f"{head} {self.description}"
        parts = [head]
        if self.total is not None:
            pct = 100.0 if self.total == 0 else 100.0 * self.count / self.total
            parts[0] = f"{head} {pct:3.0f}%"
        parts.append(f"elapsed {format_duration(elapsed)}")
        if self.total is not None:
            if self.count <= 0:
                parts.append("eta ?")
            else:
                remaining = max(0, self.total - self.count)
                parts.append(f"eta {format_duration(elapsed / self.count * remaining)}")
        if self.message:
            parts.append(self.message)
        return " | ".join(parts)

    # ------------------------------------------------------------ internals
    def _counter(self) -> str:
        width = len(str(self.total))
        return f"[{self.count:>{width}d}/{self.total}]"

    def _write(self, now: float) -> None:
        line = self.format_line(now)
        if self._tty:
            pad = " " * max(0, self._last_len - len(line))
            self.stream.write("\r" + line + pad)
            self._last_len = len(line)
        else:
            self.stream.write(line + "\n")
        self._flush()
        self._last_write = now
        self._written_count = self.count

    def _flush(self) -> None:
        flush = getattr(self.stream, "flush", None)
        if flush is not None:
            try:
                flush()
            except (ValueError, OSError):
                pass

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(total={self.total!r}, description={self.description!r}, "
            f"count={self.count}, enabled={self.enabled})"
        )


class NullProgress(Progress):
    """A :class:`Progress` that counts but never writes anything.

    Parameters
    ----------
    total : int or None, optional
        Expected number of items (kept for introspection only).
    description : str, optional
        Label (kept for introspection only).
    """

    def __init__(self, total: int | None = None, description: str = "") -> None:
        super().__init__(total, description, stream=sys.stderr, enabled=False)


def progress_from_flag(enabled: bool, total: int | None, description: str = "") -> Progress:
    """Build a reporter from a command-line style on/off flag.

    Parameters
    ----------
    enabled : bool
        ``True`` for a :class:`Progress` writing to ``sys.stderr``,
        ``False`` for a silent :class:`NullProgress`.
    total : int or None
        Expected number of items.
    description : str, optional
        Label printed on each line.

    Returns
    -------
    Progress
        A reporter usable as a context manager.
    """
    if enabled:
        return Progress(total, description)
    return NullProgress(total, description)
