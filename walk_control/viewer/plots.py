"""Time plots beside the scene: reference, model and measured ZMP and CoM per axis (uPlot).

:class:`PlotSeries` holds the values per sample ``k`` (numpy arrays indexed by ``k``, NaN
where a topic had nothing), decoding the recording window by window as the plots ask;
:func:`window` cuts the part around the scene's time and adds the cursor, a vertical line at
``t`` (uPlot's own cursor follows the mouse only).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from walk_control.viewer.recording import Recording

__all__ = ["CURSOR_LABEL", "CURSOR_SCALE", "SERIES", "PlotSeries", "PlotWindow", "window"]

#: (label, colour) of the plotted quantities, in column order.
SERIES: tuple[tuple[str, str], ...] = (
    ("reference ZMP", "#1ea03c"),
    ("model ZMP p̂", "#1e3cc8"),
    ("measured ZMP", "#00bed2"),
    ("model CoM ĉ", "#141414"),
    ("measured CoM", "#8c8c8c"),
    ("true CoM", "#c800c8"),
)
CURSOR_COLOUR = "#ff8c00"
CURSOR_LABEL = "now"
CURSOR_SCALE = "cursor"


class PlotSeries:
    """Values of :data:`SERIES` for both axes per sample ``k``, decoded lazily: only the
    messages of the windows asked for (:meth:`update`), each once."""

    _TOPICS = ("/walk/zmp_reference", "/walk/controller_state", "/sim/ground_truth/com")

    def __init__(self, recording: Recording) -> None:
        self.recording = recording
        self._reset()

    def _reset(self) -> None:
        self.generation = self.recording.generation
        self.k0: int | None = None
        self.values = np.full((len(SERIES), 2, 0), math.nan)  # series, axis, k - k0
        self.n = 0  # samples in use (the arrays grow in blocks)
        self._done: dict[str, np.ndarray] = {t: np.zeros(0, bool) for t in self._TOPICS}

    @property
    def k_range(self) -> tuple[int, int] | None:
        if self.k0 is None or self.n == 0:
            return None
        return self.k0, self.k0 + self.n - 1

    def _fit(self, k_first: int, k_last: int) -> None:
        """Make room for samples ``k_first..k_last``."""
        if self.k0 is None:
            self.k0 = k_first
        if k_first < self.k0:  # grow at the front
            pad = np.full((len(SERIES), 2, self.k0 - k_first), math.nan)
            self.values = np.concatenate([pad, self.values], axis=2)
            self.n += self.k0 - k_first
            self.k0 = k_first
        need = k_last - self.k0 + 1
        if need > self.values.shape[2]:
            grow = max(need - self.values.shape[2], 1000)
            pad = np.full((len(SERIES), 2, grow), math.nan)
            self.values = np.concatenate([self.values, pad], axis=2)
        self.n = max(self.n, need)

    def update(self, t0_s: float, t1_s: float) -> None:
        """Decode what is still missing of the messages stamped in ``[t0, t1]``."""
        rec = self.recording
        dt_ns = round(rec.dt * 1e9)
        with rec.lock:
            if rec.generation != self.generation:
                self._reset()
            span = rec.time_range()
            if span is None:
                return
            self._fit(span[0] // dt_ns, span[1] // dt_ns)
            lo, hi = round(t0_s * 1e9), round(t1_s * 1e9)
            v = self.values
            for topic in self._TOPICS:
                ch = rec[topic]
                done = self._done[topic]
                if len(done) < len(ch):
                    done = self._done[topic] = np.concatenate(
                        [done, np.zeros(len(ch) - len(done), bool)]
                    )
                i0 = bisect.bisect_left(ch.stamps, lo)
                i1 = bisect.bisect_right(ch.stamps, hi)
                for j in np.flatnonzero(~done[i0:i1]) + i0:
                    done[j] = True
                    value = ch.value(int(j))
                    if value is None:
                        continue
                    i = round(ch.stamps[j] / dt_ns) - self.k0
                    if topic == "/walk/zmp_reference":
                        v[0, :, i] = value[0]
                    elif topic == "/sim/ground_truth/com":
                        v[5, :, i] = value[:2]
                    else:
                        for row, (kx, ky) in (
                            (1, ("zmp_x", "zmp_y")),
                            (2, ("meas_zmp_x", "meas_zmp_y")),
                            (3, ("com_x", "com_y")),
                            (4, ("meas_com_x", "meas_com_y")),
                        ):
                            v[row, 0, i] = value.get(kx, math.nan)
                            v[row, 1, i] = value.get(ky, math.nan)


@dataclass(frozen=True)
class PlotWindow:
    """One axis's plot data: x = time [s] and one array per shown series, plus the cursor."""

    t: np.ndarray
    columns: tuple[np.ndarray, ...]
    labels: tuple[str, ...]
    colours: tuple[str, ...]


def _bridged(c: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """``c`` with its gaps (NaN) bridged linearly and held at the ends; ``None`` if it has no
    value at all. uPlot leaves a gap only for ``null``, which viser's float arrays cannot
    carry, and one NaN would break its autoscale."""
    ok = np.isfinite(c)
    if not ok.any():
        return None
    if ok.all():
        return c
    return np.interp(t, t[ok], c[ok])


def window(
    series: PlotSeries, axis: int, t_s: float, before_s: float, after_s: float
) -> PlotWindow | None:
    """The samples in ``[t - before, t + after]`` of ``axis`` (0 = x, 1 = y), with the cursor
    as one more column on its own scale (:data:`CURSOR_SCALE`, range 0..1): four extra x
    values equal to ``t`` where it goes −1 → 0 → 1 → −1 (a vertical line over the plot's
    height), −1 everywhere else (outside the range: uPlot clips it away)."""
    if series.k_range is None:
        return None
    dt = series.recording.dt
    k0 = series.k0 or 0
    i_lo = max(0, math.floor((t_s - before_s) / dt) - k0)
    i_hi = min(series.n, math.ceil((t_s + after_s) / dt) - k0 + 1)
    if i_hi - i_lo < 2:
        return None
    t = (np.arange(i_lo, i_hi) + k0) * dt
    cols, shown = [], []
    for s in range(len(SERIES)):
        c = _bridged(series.values[s, axis, i_lo:i_hi], t)
        if c is not None:
            cols.append(c)
            shown.append(s)
    if not cols:
        return None
    t_s = min(max(t_s, float(t[0])), float(t[-1]))
    j = int(np.searchsorted(t, t_s))
    t_out = np.concatenate([t[:j], np.full(4, t_s), t[j:]])
    out = [np.concatenate([c[:j], np.full(4, np.interp(t_s, t, c)), c[j:]]) for c in cols]
    cursor = np.full(len(t_out), -1.0)
    cursor[j + 1], cursor[j + 2] = 0.0, 1.0
    out.append(cursor)
    labels = (*(SERIES[s][0] for s in shown), CURSOR_LABEL)
    colours = (*(SERIES[s][1] for s in shown), CURSOR_COLOUR)
    return PlotWindow(t_out, tuple(out), labels, colours)
