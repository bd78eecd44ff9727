"""The timed show: what the drones fly (:class:`TimedShow`), its lights, and joining shows."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from skyform.core import curve
from skyform.core.types import Progress

# (measured: 0.5 -> 0.95 shortens seed-triangle 1.88 -> 1.68 x ideal, seed-10x5 10-20 %;
# the forward/backward pass still finds the rest from the bound a x + b |w| <= a_max)


def scaled_progress(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """A progress callback that maps its own (done, total) onto lo..hi of 100 on ``progress``."""
    if progress is None:
        return None

    def cb(done, total, *_):
        progress(round(lo + (hi - lo) * min(done, total) / max(total, 1)), 100)

    return cb


@dataclass(frozen=True)
class Lights:
    """Light keyframes: at ``times[k]`` drone ``i`` shows ``colors[k, i]``; linear fade between
    keyframes, the last colour held to the end.

    times : (K,) [s], strictly increasing, K >= 1.
    colors : (K, n, 3) uint8 RGB.
    """

    times: np.ndarray
    colors: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64)
        c = np.asarray(self.colors)
        if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) <= 0) or not np.isfinite(t).all():
            raise ValueError("light keyframe times must be 1-D, finite, strictly increasing")
        if c.ndim != 3 or c.shape[0] != t.size or c.shape[2] != 3 or c.dtype != np.uint8:
            raise ValueError(f"light colours must be uint8 of shape ({t.size}, n, 3)")
        object.__setattr__(self, "times", t)

    @classmethod
    def constant(cls, colors: tuple[str, ...] | list[str]) -> Lights:
        """One keyframe at t = 0 with the ``#rrggbb`` colour of each drone."""
        rgb = np.array([[int(c[k : k + 2], 16) for k in (1, 3, 5)] for c in colors], np.uint8)
        return cls(np.zeros(1), rgb[None])

    def shifted(self, dt: float) -> Lights:
        return Lights(self.times + dt, self.colors)


@dataclass(frozen=True)
class TimedShow:
    """Timed trajectories: what the drones fly.

    Attributes
    ----------
    times : (k,) sample times [s], strictly increasing, ``times[0] == 0``.
    positions : (k, n, 3) positions at the samples [m].
    names : drone names, (n,).
    colors : ``"#rrggbb"`` per drone, (n,).
    duration : the show's length [s] (``times[-1]``).
    velocities : (k, n, 3) [m/s] of the flown curve at the samples, or None: then the velocities
        of the clamped C2 cubic spline through the samples
        (:func:`skyform.core.curve.spline_velocities`)
        are used. Between samples each drone flies the cubic Hermite piece of its positions and
        these velocities.
    info : how the show was timed (limits, smoothing, iterations); JSON-able.
    lights : :class:`Lights` keyframes, or None: the constant colour of ``colors`` per drone.
    segments : ``(name, t0, t1)`` spans [s]: ``takeoff``, ``show``, ``landing`` and, for shows,
        one per scene; empty means the whole show is one ``show`` segment.
    """

    times: np.ndarray
    positions: np.ndarray
    names: tuple[str, ...]
    colors: tuple[str, ...]
    duration: float
    velocities: np.ndarray | None = None
    info: dict = field(default_factory=dict, compare=False)
    lights: Lights | None = None
    segments: tuple[tuple[str, float, float], ...] = ()

    def __post_init__(self) -> None:
        t = np.asarray(self.times)
        p = np.asarray(self.positions)
        if t.ndim != 1 or t.size < 1 or t[0] != 0 or np.any(np.diff(t) <= 0):
            raise ValueError("times must be 1-D, start at 0 and increase strictly")
        if p.ndim != 3 or p.shape[0] != t.size or p.shape[2] != 3:
            raise ValueError(f"positions must have shape ({t.size}, n, 3), got {p.shape}")
        if len(self.names) != p.shape[1] or len(self.colors) != p.shape[1]:
            raise ValueError("names and colors need one entry per drone")
        if self.velocities is not None and np.shape(self.velocities) != p.shape:
            raise ValueError("velocities must have the shape of positions")
        if not np.isfinite(p).all():
            raise ValueError("positions must be finite")
        if self.velocities is not None and not np.isfinite(self.velocities).all():
            raise ValueError("velocities must be finite")
        if self.lights is not None and self.lights.colors.shape[1] != p.shape[1]:
            raise ValueError("lights need one colour per drone")
        for name, t0, t1 in self.segments:
            if not (0 <= t0 <= t1 <= t[-1] + 1e-9):
                raise ValueError(f"segment {name!r} ({t0}, {t1}) is outside the show")

    def segment(self, name: str) -> tuple[float, float] | None:
        """(t0, t1) of the first segment called ``name``, or None."""
        for nm, t0, t1 in self.segments:
            if nm == name:
                return float(t0), float(t1)
        return None

    def with_(self, **changes) -> TimedShow:
        """A copy with some fields replaced (validated again)."""
        from dataclasses import replace

        return replace(self, **changes)

    @property
    def n_drones(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_samples(self) -> int:
        return int(self.times.shape[0])

    def curve_velocities(self) -> np.ndarray:
        """(k, n, 3) velocities of the flown curve at the samples [m/s]."""
        if self.velocities is not None:
            return np.asarray(self.velocities, dtype=np.float64)
        return curve.spline_velocities(self.times, self.positions)

    def at(self, t) -> np.ndarray:
        """Positions on the flown curve at times ``t`` (clipped to [0, duration]), (k, n, 3)."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), 0.0, self.times[-1])
        if self.n_samples == 1:
            return np.repeat(self.positions[:1], t.size, axis=0)
        v = self.curve_velocities()
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_samples - 2)
        h = (self.times[i + 1] - self.times[i])[:, None, None]
        u = (t - self.times[i])[:, None, None] / h
        p = self.positions
        return curve.hermite(p[i], p[i + 1], v[i], v[i + 1], h, u)

    def at_each(self, t) -> np.ndarray:
        """(n, 3) each drone ``i``'s position on the flown curve at its own time ``t[i]`` [s]
        (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.times[-1])
        if self.n_samples == 1:
            return np.asarray(self.positions[0], dtype=np.float64).copy()
        v = self.curve_velocities()
        j = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.n_samples - 2)
        d = np.arange(self.n_drones)
        h = (self.times[j + 1] - self.times[j])[:, None]
        u = (t - self.times[j])[:, None] / h
        p = self.positions
        return curve.hermite(p[j, d], p[j + 1, d], v[j, d], v[j + 1, d], h, u)


def concat(shows: list[TimedShow], holds: list[float] | tuple[float, ...] = ()) -> TimedShow:
    """Phases one after the other, hovering ``holds[k]`` seconds between phase k and k + 1.

    Each phase must end where the next begins (to 1 mm) and at rest (as :func:`time_frames`
    makes them). Names, colours and the info of the first phase are kept; lights keyframes and
    segments are shifted to the new times (a phase without lights shows its constant colours).
    """
    if not shows:
        raise ValueError("concat needs at least one show")
    holds = list(holds) if holds else [0.0] * (len(shows) - 1)
    if len(holds) != len(shows) - 1 or any(not (h >= 0 and math.isfinite(h)) for h in holds):
        raise ValueError("concat needs one finite hold >= 0 s between each two shows")
    n = shows[0].n_drones
    ts, ps, vs, lt, lc, segs = [], [], [], [], [], []
    t0 = 0.0
    last = np.asarray(shows[0].positions[0])
    any_lights = any(s.lights is not None for s in shows)
    for k, sh in enumerate(shows):
        if sh.n_drones != n:
            raise ValueError("every show in concat needs the same drones")
        v = sh.curve_velocities()
        if k:
            gap = float(np.abs(sh.positions[0] - last).max())
            if gap > 1e-3:
                raise ValueError(f"show {k} starts {gap:.3f} m from where show {k - 1} ends")
            h = holds[k - 1]
            if h > 0:
                ts.append(np.array([t0 + h]))
                ps.append(last[None].copy())
                vs.append(np.zeros((1, n, 3)))
                t0 += h
            ts.append(sh.times[1:] + t0)
            ps.append(sh.positions[1:])
            vs.append(v[1:])
        else:
            ts.append(sh.times.copy())
            ps.append(sh.positions)
            vs.append(v)
        if any_lights:
            li = sh.lights if sh.lights is not None else Lights.constant(sh.colors)
            lt.append(li.times + t0)
            lc.append(li.colors)
        for nm, a, b in sh.segments:
            segs.append((nm, round(a + t0, 9), round(b + t0, 9)))
        t0 += sh.duration
        last = np.asarray(sh.positions[-1])
    times = np.concatenate(ts)
    lights = None
    if any_lights:
        lti, lco = np.concatenate(lt), np.concatenate(lc)
        keep = np.append(np.diff(lti) > 0, True)  # a later phase's keyframe wins a tie
        lights = Lights(lti[keep], lco[keep])
    return TimedShow(
        times=times,
        positions=np.concatenate(ps),
        names=shows[0].names,
        colors=shows[0].colors,
        duration=float(times[-1]),
        velocities=np.concatenate(vs),
        info=dict(shows[0].info),
        lights=lights,
        segments=tuple(segs),
    )
