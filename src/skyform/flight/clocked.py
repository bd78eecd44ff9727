"""Timing on the planner's clock: every drone flies iteration k at the clock's tau_k.

A plan against moving solids (docs/method.md, "Moving obstacles") kept its clearance from each
solid where the solid stands at tau_k; the show keeps it only if the drones fly iteration k then.
:func:`time_clocked` times the frames so: drone i passes frame k at ``T_i(k) = tau_k - tau_0``
(the show's clock starts at the show segment), except on the last stretch before its goal,
where it brakes at ``max_acceleration`` (a drone cannot stop in one step) and so runs behind the
clock by at most ``v / (2 a)``, and wherever the clock would ask for more than the speed limits
(``SHARE`` of them), where it falls behind too. A drone that has arrived holds its goal. The
positions are linear between frames and sampled at ``rate_hz``; the flown curve is the spline
through those samples. Whether that is close enough to the clock is the check's question: it
judges the show against the solids at the real time.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from skyform.core.timed import TimedShow
from skyform.flight.smooth import smoothed_frames
from skyform.scenario.model import Limits

SHARE = 0.97  # of the speed limits
TIME_SIGMA_S = 0.5  # [s] the widest Gaussian in time over the sampled positions
# the Gaussians tried, widest first (skyform.pipeline keeps the first whose show passes check)
SIGMAS_S = (0.5, 0.4, 0.3, 0.2, 0.1, 0.0)
PAD_SIGMAS = 3.0  # the hover added before and after, in TIME_SIGMA_S (the Gaussian's reach)
FINE = 4  # positions sampled FINE x rate_hz for the Gaussian, then every FINE-th kept
SMOOTH_M = 1.0  # [m] the Gaussian's width along the path (as the other timings' default)


def frame_times(traj: np.ndarray, clock: np.ndarray, limits: Limits) -> np.ndarray:
    """(K + 1, n) the time [s] from the clock's tau_0 at which each drone passes each frame.

    ``traj`` (K + 1, n, 3), ``clock`` (K + 1,) increasing [s]. Vectorised over drones."""
    tau = np.asarray(clock, dtype=np.float64)[: traj.shape[0]]
    dtau = np.diff(tau)[:, None]  # (K, 1)
    d = np.diff(traj, axis=0)
    ds = np.linalg.norm(d, axis=2)  # (K, n)
    v_clock = ds / dtau
    # the speed limits, horizontal and vertical, per step (its direction's share of each)
    with np.errstate(invalid="ignore", divide="ignore"):
        cap_xy = np.where(
            ds > 0, SHARE * limits.max_speed_xy * ds / np.hypot(d[..., 0], d[..., 1]), np.inf
        )
        cap_z = np.where(ds > 0, SHARE * limits.max_speed_z * ds / np.abs(d[..., 2]), np.inf)
    v = np.minimum(v_clock, np.minimum(cap_xy, cap_z))
    with np.errstate(invalid="ignore", divide="ignore"):
        dt = np.where(ds > 0, np.maximum(dtau, ds / np.where(v > 0, v, 1.0)), dtau)
    return np.vstack([np.zeros((1, ds.shape[1])), np.cumsum(dt, axis=0)])


def _sample(T: np.ndarray, traj: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(k, n, 3) positions at ``times`` of drones passing frame j at T[j, i], linear between
    frames, held after the last. One search over all drones (offset per drone), no loop."""
    K1, n = T.shape
    span = float(T[-1].max()) + 1.0
    flat = (T + span * np.arange(n)[None, :]).T.reshape(-1)  # increasing, drone by drone
    q = times[:, None] + span * np.arange(n)[None, :]  # (k, n)
    j = np.searchsorted(flat, q, side="right") - 1 - (K1 * np.arange(n))[None, :]
    j = np.clip(j, 0, K1 - 2)
    i = np.broadcast_to(np.arange(n)[None, :], j.shape)
    t0, t1 = T[j, i], T[j + 1, i]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.clip(np.where(t1 > t0, (times[:, None] - t0) / (t1 - t0), 1.0), 0.0, 1.0)
    return traj[j, i] + u[..., None] * (traj[j + 1, i] - traj[j, i])


def time_clocked(result, clock: np.ndarray, limits: Limits | None = None,
                 rate_hz: float = 5.0, hold: float = 0.0,
                 smooth_m: float = SMOOTH_M,
                 sigma_s: float = TIME_SIGMA_S, frames: np.ndarray | None = None,
                 ) -> TimedShow:  # fmt: skip
    """The plan timed on its clock (module docstring): a show whose time ``hold`` [s] (the
    drones hovering at their starts until then) is the clock's tau_0. ``frames`` (K + 1, n, 3)
    replace the plan's iterations (e.g. shortcut ones, frame k still flown at tau_k)."""
    lim = limits if limits is not None else result.scenario.limits
    traj = result.trajectory if frames is None else frames
    if smooth_m > 0 and traj.shape[0] > 2:
        # the re-checked Gaussian along the iterations (the corridor would see the solids
        # standing still): frame k stays iteration k, moved by at most a few centimetres
        q, _ = smoothed_frames(result, lim, smooth_m=smooth_m, corridor=False, frames=frames)
        if q.shape == traj.shape:
            traj = q
    if traj.shape[0] < 2:
        traj = np.concatenate([traj, traj])
    clock = np.asarray(clock, dtype=np.float64)
    T = frame_times(traj, clock, lim)
    behind = T - (clock[: T.shape[0]] - clock[0])[:, None]
    pad = PAD_SIGMAS * TIME_SIGMA_S  # (the largest sigma's: tau_0 at the same show time)
    T = T + hold + pad
    # the hover at the starts (hold + pad), and at the goals after the last arrival (pad)
    traj = np.concatenate([traj[:1], traj])
    T = np.vstack([np.zeros((1, T.shape[1])), T])
    end = float(T[-1].max()) + pad
    fine = FINE * rate_hz
    k = max(2, int(np.ceil(end * fine)) + 1)
    t_fine = np.linspace(0.0, end, k)
    pos = _sample(T, traj, t_fine)
    # a Gaussian in time: the pace changes of the steps (held steps, slides, a catch-up) are
    # spread over about a second, so the acceleration stays bounded; ends held (hovering)
    if sigma_s > 0:
        pos = gaussian_filter1d(pos, sigma_s * (k - 1) / end, axis=0, mode="nearest")
    pos[0], pos[-1] = traj[0], traj[-1]
    times, pos = t_fine[::FINE], pos[::FINE]
    if times[-1] < end:
        times, pos = np.append(times, end), np.concatenate([pos, traj[-1:]])
    info = {
        "limits": lim.model_dump(),
        "rate_hz": float(rate_hz),
        "iterations": int(traj.shape[0] - 1),
        "method": "clocked",
        "clock_start_s": float(clock[0]),
        "hold_s": float(hold),
        "time_sigma_s": float(sigma_s),
        "clock_start_in_show_s": float(hold + pad),
        "most_behind_clock_s": float(behind.max()),
    }
    return TimedShow(
        times=times, positions=pos, names=tuple(result.setup.names),
        colors=tuple(result.setup.colors), duration=float(times[-1]), info=info,
    )  # fmt: skip
