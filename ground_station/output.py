"""Console output of the ground station: result lines, notes and a one-line progress bar."""

from __future__ import annotations

import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Out:
    json: bool
    quiet: bool

    def line(self, text: str) -> None:
        """A result line on stdout (not with --json or -q)."""
        if not self.quiet and not self.json:
            print(text, flush=True)

    def info(self, text: str) -> None:
        """A note or progress line on stderr (not with -q)."""
        if not self.quiet:
            print(text, file=sys.stderr, flush=True)


class ProgressBar:
    """A one-line progress bar on stderr when stderr is a terminal (and not -q); elsewhere retries
    are still reported, one line each, so a slow link is never silent."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()
        self.verbose = enabled
        self.shown = False
        self.retries = 0
        self._last = (0.0, 0.0, "")

    def __call__(self, done: float, total: float, extra: str = "") -> None:
        self._last = (done, total, extra)
        if not self.enabled:
            return
        frac = 0.0 if total <= 0 else min(1.0, max(0.0, done / total))
        n = int(frac * 30)
        retry = f" ({self.retries} re-sent)" if self.retries else ""
        sys.stderr.write(
            f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {frac * 100:5.1f}% {extra}{retry}\x1b[K"
        )
        sys.stderr.flush()
        self.shown = True

    def retry(self, what: str, attempt: int) -> None:
        """Called before a re-send: shown in the bar, or as a line every 5th re-send otherwise."""
        self.retries += 1
        if self.enabled:
            self(*self._last)
        elif self.verbose and self.retries % 5 == 1:
            print(
                f"{self.label}: re-sending (waiting for {what}, attempt {attempt + 1}; "
                f"{self.retries} re-sent so far)",
                file=sys.stderr,
                flush=True,
            )

    def done(self) -> None:
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.shown = False
