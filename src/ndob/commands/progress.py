"""A one-line progress bar for long-running commands."""

from __future__ import annotations

import sys


class ProgressBar:
    """A one-line progress bar on a stream (stderr), redrawn in place; silent when off."""

    def __init__(self, label: str, enabled: bool, stream=None, width: int = 30) -> None:
        self.label = label
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._last = -1

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        pct = int(round(100 * min(max(fraction, 0.0), 1.0)))
        if pct == self._last:
            return
        self._last = pct
        filled = self.width * pct // 100
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {pct:3d}%")
        self.stream.flush()

    def done(self, message: str = "") -> None:
        if self.enabled:
            self.stream.write(f"\r{self.label} {message}".ljust(len(self.label) + self.width + 8))
            self.stream.write("\n")
            self.stream.flush()
