"""A progress line on stderr for long bakes: shown only on a terminal (or when forced), only
once a bake has run for a second, and never with --quiet."""
from __future__ import annotations

import os
import sys
import time


class Progress:
    def __init__(self, enabled: bool | None = None, delay: float = 1.0, stream=None, label: str = "baking"):
        self.stream = stream or sys.stderr
        if enabled is None:
            forced = os.environ.get("GLTFBAKE_PROGRESS")
            enabled = forced == "1" if forced in ("0", "1") else self.stream.isatty()
        self.enabled = enabled
        self.delay = delay
        self.label = label
        self.start = time.monotonic()
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or (not self.shown and time.monotonic() - self.start < self.delay and done < total):
            return
        if not self.shown and done >= total and time.monotonic() - self.start < self.delay:
            return  # finished before it was worth a line
        self.shown = True
        width = 30
        fill = int(width * done / max(total, 1))
        self.stream.write(f"\r{self.label} [{'#' * fill}{'-' * (width - fill)}] {done}/{total} frames")
        self.stream.flush()

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False
