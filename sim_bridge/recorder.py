"""Headless GIF of a run: TinyRenderer frames (``NaoWorld.render``) every n-th tick → imageio."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np


class _Renderable(Protocol):
    def render(self, width: int = ..., height: int = ...) -> np.ndarray: ...


class GifRecorder:
    """Collect one frame every ``every`` ticks (cheap: 320×240), write a GIF at ``save()``."""

    def __init__(
        self,
        path: str | Path,
        every: int = 5,
        width: int = 320,
        height: int = 240,
        dt: float = 0.01,
    ) -> None:
        if every < 1 or width < 16 or height < 16:
            raise ValueError("GifRecorder: every >= 1, width/height >= 16 required")
        self.path = Path(path)
        self.every = int(every)
        self.width = int(width)
        self.height = int(height)
        self.dt = float(dt)
        self.frames: list[np.ndarray] = []

    def maybe_capture(self, world: _Renderable, tick: int) -> bool:
        """Render if ``tick`` is a multiple of ``every``; True if a frame was taken."""
        if tick % self.every:
            return False
        self.frames.append(world.render(self.width, self.height))
        return True

    #: [s] a generous bound of the time :meth:`save` takes per frame (measured ~10 ms for
    #: 320×240 on an idle core); the bridge asks its process for this much clean-up time
    SAVE_SECONDS_PER_FRAME = 0.1

    def save_budget(self) -> float:
        """[s] how long :meth:`save` may take (the clean-up deadline of the process)."""
        scale = self.width * self.height / (320 * 240)
        return 5.0 + self.SAVE_SECONDS_PER_FRAME * scale * len(self.frames)

    def save(self) -> Path | None:
        """Write the GIF (real-time playback speed); None if there are no frames.

        Written to a temporary name and renamed when complete: an interrupted save leaves no
        partial (or 0-byte) file under :attr:`path`, and an older file there is removed first
        so that a file at ``path`` is always this run's."""
        self.path.unlink(missing_ok=True)
        if not self.frames:
            return None
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".part.gif")
        imageio.mimsave(tmp, self.frames, duration=self.every * self.dt, loop=0)
        tmp.replace(self.path)
        return self.path
