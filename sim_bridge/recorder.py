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

    def save(self) -> Path | None:
        """Write the GIF (real-time playback speed); None if there are no frames."""
        if not self.frames:
            return None
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimsave(self.path, self.frames, duration=self.every * self.dt, loop=0)
        return self.path
