"""Local minima: detection, episodes, classification and the escapes (docs/method.md, E9-E11).

Compiled per-drone kernels, called by the planner's compiled step (:mod:`skyform.apf.stepper`) for
each drone of a pass after its force is computed and before it moves; their state is
:class:`MinimaState` (arrays only, no reference to the planner).

Detection (the paper): a drone that is not at its goal is *stuck* when
``|U_all(t+1) - U_all(t)| < U_min`` (for a drone whose goal is static; a follower keeping pace
with its slot has a constant U_all without being stuck). Ours beside it: a drone is also stuck
when it *oscillates*, i.e. after ``OSC_WINDOW`` steps it is less than one step d from where it was.

Classification from the obstacles within rho_obs whose repulsion is not negligible:

* one such obstacle: **Type 1** -> the paper's escape force (E9): magnitude |F_obs^{i,j}|,
  horizontal, along a tangent from the drone to the obstacle's cross-section
  (:func:`skyform.geometry.obstacles.tangent_one`), turning to the side of the goal;
* two or more: **Type 2** -> the weighted repulsion (E10/E11): sum_j w_j F_obs^{i,j} with
  normalised inverse-distance weights w_j = (1/rho_j) / sum_k (1/rho_k);
* none, but other drones within rho_rep: **Type 3** (ours) -> keep right of the goal direction,
  magnitude |F_rep|;
* nothing in range: type 0, counted, nothing to escape from.

An escape lasts until the drone arrives, or every obstacle involved is behind it, or it has flown
pi (r_j + rho_obs) of path; Type 3 lasts ``OSC_WINDOW`` steps; with no escape the drone is
released when it moves on by itself.

**Episodes** (counting, the same rule for every method): an episode begins when a drone is
detected stuck while not already in one, and ends only on real progress: the drone leaves the
ball of radius rho_obs around the point where the episode began, or it arrives within the goal
tolerance of its current goal and leaves that ball before it is detected stuck again (a drone
that touches a moving slot's tolerance and is stuck again inside the ball is still in the same
stay; :meth:`MinimaState.events` joins such rows). One :class:`Event` per episode, with its
duration and how often the drone was detected stuck during it.
"""

from __future__ import annotations

import math

import numpy as np

from skyform.apf.kernels import (
    P_CLEAR,
    P_EP_BALL,
    P_RHO_OBS,
    P_STEP,
    P_TOL,
    P_U_MIN,
    S_ESCALATE,
    S_KEEP_CLEAR,
    S_KEEP_RIGHT,
    S_SUBGOAL,
    S_TANGENT,
    S_WEIGHTED,
    norm3,
)
from skyform.apf.result import Event, EventType
from skyform.core.jit import njit
from skyform.geometry.obstacles import clearance_normal_one, tangent_one

OSC_WINDOW = 8  # [iterations] window of the oscillation test
NEGLIGIBLE = 0.05  # an obstacle's repulsion below this fraction of the largest one is ignored
TYPE_DRONES = int(EventType.drones)
TYPE_OTHER = int(EventType.other)

# escape codes (bits), in the order they are named
ESC_WEIGHTED, ESC_LEFT, ESC_RIGHT, ESC_KEEP_RIGHT, ESC_APPROACH = 1, 2, 4, 8, 16
_ESC_NAMES = ((ESC_WEIGHTED, "weighted"), (ESC_LEFT, "tangent-left"),
              (ESC_RIGHT, "tangent-right"), (ESC_KEEP_RIGHT, "keep-right"),
              (ESC_APPROACH, "approach"))  # fmt: skip
KIND_APPROACH = 4  # escape state (not an event type): flying to a goal in plain view (ours)

# event table columns (int64)
E_IT, E_DRONE, E_TYPE, E_ESC, E_DUR, E_DET = range(6)

__all__ = ["OSC_WINDOW", "TYPE_DRONES", "TYPE_OTHER", "Event", "EventType", "MinimaState"]


def escape_name(code: int) -> str:
    return "+".join(name for bit, name in _ESC_NAMES if code & bit) or "none"


class MinimaState:
    """Every drone's local-minimum state, and the episodes found so far (arrays for the
    compiled step; :attr:`events` turns the episode table into :class:`Event` records)."""

    def __init__(self, n: int, m: int, capacity: int = 64):
        self.prev_u = np.full(n, np.nan)
        self.history = np.full((OSC_WINDOW, n, 3), np.nan)  # ring buffer of positions
        self.calls = np.zeros(n, np.int64)
        self.stuck = np.zeros(n, np.bool_)
        self.kind = np.zeros(n, np.int64)  # 0 none / other, 1, 2, 3; 4 approach (KIND_APPROACH)
        self.obstacle = np.full(n, -1, np.int64)  # prioritised obstacle (Type 1/2)
        self.side = np.zeros(n)  # +1 turn left (counter-clockwise), -1 right
        self.budget = np.zeros(n)  # path left before the escape ends [m]
        self.tangent = np.zeros(n, np.bool_)  # the tangent escape is on for this drone
        self.last_stuck = np.full((n, 3), np.nan)  # where the drone last got stuck [m]
        self.involved = np.zeros((n, max(m, 1)), np.bool_)
        self.episode = np.full(n, -1, np.int64)  # open episode's row in the table, or -1
        self.ep_pos = np.zeros((n, 3))
        self.ev_int = np.zeros((capacity, 6), np.int64)
        self.ev_pos = np.zeros((capacity, 3))
        self.ev_obs = np.zeros((capacity, max(m, 1)), np.bool_)
        self.count = np.zeros(1, np.int64)  # rows used
        self.detected = np.zeros(n, np.bool_)  # just detected stuck (for the complete escape)

    def arrays(self) -> tuple:
        return (self.prev_u, self.history, self.calls, self.stuck, self.kind, self.obstacle,
                self.side, self.budget, self.tangent, self.last_stuck, self.involved,
                self.episode, self.ep_pos, self.detected)  # fmt: skip

    def end_escape(self, i: int) -> None:
        """End drone i's escape now (its sub-goals start: it flies the plain field to them; the
        open episode stays open until the drone makes real progress)."""
        self.stuck[i] = False
        self.kind[i] = 0
        self.tangent[i] = False
        self.obstacle[i] = -1
        self.involved[i, :] = False
        self.history[:, i, :] = np.nan

    def table(self) -> tuple:
        return self.ev_int, self.ev_pos, self.ev_obs, self.count

    def room(self, need: int) -> None:
        """Make room for ``need`` more episodes."""
        cap = self.ev_int.shape[0]
        used = int(self.count[0])
        if used + need <= cap:
            return
        new = max(2 * cap, used + need)
        for name in ("ev_int", "ev_pos", "ev_obs"):
            a = getattr(self, name)
            b = np.zeros((new, *a.shape[1:]), a.dtype)
            b[:used] = a[:used]
            setattr(self, name, b)

    def events(
        self,
        iterations: int,
        trajectory: np.ndarray | None = None,
        ball: float | None = None,
    ) -> list[Event]:
        """The episodes as :class:`Event` records; an open one's duration runs to
        ``iterations`` (the end of the plan).

        With ``trajectory`` ((iterations + 1, n, 3) [m]) and ``ball`` (the episode ball's radius,
        rho_obs [m]), an episode that ended on arrival and is followed by the same drone's next
        one before the drone ever left the ball around where the first began is the same stay:
        the two are one episode (a drone creeping at the edge of a moving slot's tolerance
        arrives and is stuck again many times over without making real progress).
        """
        rows = self._merged_rows(iterations, trajectory, ball)
        out = []
        for it, drone, typ, esc, dur, det, r in rows:
            px, py, pz = self.ev_pos[r]
            out.append(
                Event(
                    iteration=it,
                    drone=drone,
                    position=(float(px), float(py), float(pz)),
                    type=typ,
                    obstacles=tuple(int(j) for j in np.nonzero(self.ev_obs[r])[0]),
                    escape=escape_name(esc),
                    duration=dur if dur >= 0 else iterations - it,
                    detections=det,
                )
            )
        return out

    def _merged_rows(
        self, iterations: int, trajectory: np.ndarray | None, ball: float | None
    ) -> list[list[int]]:
        """The episode table's rows as [iteration, drone, type, escape, duration, detections,
        row], stays of one drone in one ball joined (see :meth:`events`)."""
        rows = [[*(int(v) for v in self.ev_int[r]), r] for r in range(int(self.count[0]))]
        if trajectory is None or ball is None:
            return rows
        last: dict[int, list[int]] = {}  # drone -> its latest (merged) row
        out = []
        for row in rows:
            it, drone = row[E_IT], row[E_DRONE]
            prev = last.get(drone)
            if prev is not None and prev[E_DUR] >= 0:
                start = self.ev_pos[prev[6]]
                d2 = ((trajectory[prev[E_IT] : it + 1, drone] - start) ** 2).sum(axis=1)
                if d2.size and float(d2.max()) <= ball * ball:
                    prev[E_ESC] |= row[E_ESC]
                    prev[E_DET] += row[E_DET]
                    prev[E_DUR] = -1 if row[E_DUR] < 0 else it + row[E_DUR] - prev[E_IT]
                    continue
            last[drone] = row
            out.append(row)
        return out


# --- compiled pieces ---------------------------------------------------------------------------


@njit
def weighted_add(rho_row, fobs_row, rho_obs, out):
    """(E10/E11) The Type 2 correction: sum_j (w_j - 1) F_obs^{i,j} with w_j = (1/rho_j) /
    sum_k (1/rho_k) over the obstacles within rho_obs, added to ``out`` (3,): the plain sum in the
    force becomes the weighted sum."""
    tot = 0.0
    m = rho_row.shape[0]
    for j in range(m):
        if rho_row[j] <= rho_obs:
            tot += 1.0 / max(rho_row[j], 1e-6)
    if tot <= 0.0:
        return
    for j in range(m):
        w = (1.0 / max(rho_row[j], 1e-6)) / tot if rho_row[j] <= rho_obs else 0.0
        for c in range(3):
            out[c] += (w - 1.0) * fobs_row[j, c]


@njit
def keep_clear_obstacles(add, rho_row, grad_row, own, rho_obs):
    """Remove, in place, every component of the escape force ``add`` (3,) that points toward an
    obstacle within rho_obs other than ``own`` (ours): against d rho/dX of that obstacle."""
    for j in range(rho_row.shape[0]):
        if j == own or not rho_row[j] <= rho_obs:
            continue
        nx, ny, nz = grad_row[j, 0], grad_row[j, 1], grad_row[j, 2]
        nn = nx * nx + ny * ny + nz * nz
        a = add[0] * nx + add[1] * ny + add[2] * nz
        if nn > 0.0 and a < 0.0:
            add[0] -= a / nn * nx
            add[1] -= a / nn * ny
            add[2] -= a / nn * nz


@njit
def keep_clear_drones(add, i, P, kk, dd, cnt):
    """Remove, in place, every component of ``add`` that points toward one of the ``cnt``
    neighbours ``kk`` of drone i (at distances ``dd``)."""
    for t in range(cnt):
        d = dd[t]
        if d <= 0.0:
            continue
        k = kk[t]
        ux = (P[k, 0] - P[i, 0]) / d
        uy = (P[k, 1] - P[i, 1]) / d
        uz = (P[k, 2] - P[i, 2]) / d
        a = add[0] * ux + add[1] * uy + add[2] * uz
        if a > 0.0:
            add[0] -= a * ux
            add[1] -= a * uy
            add[2] -= a * uz


@njit
def _side(i, j, P, G, of, inv_row):
    """+1: turn left (counter-clockwise seen from above) around obstacle j; -1: right. With other
    obstacles involved (Type 2), away from their centroid; otherwise to the side the goal lies on
    relative to the line of sight to j's centre (a tie -> left)."""
    cx = of[j, 0] - P[i, 0]
    cy = of[j, 1] - P[i, 1]
    sx = 0.0
    sy = 0.0
    cnt = 0
    for jj in range(inv_row.shape[0]):
        if inv_row[jj] and jj != j:
            sx += of[jj, 0]
            sy += of[jj, 1]
            cnt += 1
    if cnt > 0:
        ox = sx / cnt - P[i, 0]
        oy = sy / cnt - P[i, 1]
        return -1.0 if cx * oy - cy * ox > 0.0 else 1.0
    gx = G[i, 0] - P[i, 0]
    gy = G[i, 1] - P[i, 1]
    cross = cx * gy - cy * gx
    scale = math.hypot(cx, cy) * math.hypot(gx, gy)
    return 1.0 if cross >= -1e-9 * max(scale, 1e-300) else -1.0


@njit
def escape_add(i, P, G, oi, of, poly, prm, sw, stuck, kind, obstacle, side, tangent, rho_row,
               grad_row, fobs_row, parts, kk, dd, cnt, F):  # fmt: skip
    """The escape force of a stuck drone i, added to ``F[i]``: Type 1 (and escalated Type 2)
    tangent, Type 2 weighting, Type 3 keep-right; ``rho_row, grad_row, fobs_row`` are its
    per-obstacle rho, d rho/dX and F_obs^{i,j}; ``parts[2]`` its F_rep; ``kk, dd, cnt`` its
    neighbours within rho_rep."""
    if not stuck[i]:
        return
    k = kind[i]
    if k == KIND_APPROACH:
        # the goal is in plain view (goal_in_sight): the obstacles' repulsion is dropped, the
        # attraction and the drones' repulsion remain (the safety layer keeps the clearance)
        for c in range(3):
            F[i, c] -= parts[1, c]
        return
    add = np.zeros(3)
    if k <= 2 and k >= 1 and tangent[i]:
        j = obstacle[i]
        ex, ey, live = tangent_one(oi, of, poly, j, P[i, 0], P[i, 1], P[i, 2], side[i])
        if live and math.isfinite(rho_row[j]):
            mag = norm3(fobs_row[j, 0], fobs_row[j, 1], fobs_row[j, 2])
            add[0] = mag * ex
            add[1] = mag * ey
            if sw[S_KEEP_CLEAR]:
                keep_clear_obstacles(add, rho_row, grad_row, j, prm[P_RHO_OBS])
                keep_clear_drones(add, i, P, kk, dd, cnt)
            for c in range(3):
                F[i, c] += add[c]
    if k == 2 and sw[S_WEIGHTED]:
        w = np.zeros(3)
        weighted_add(rho_row, fobs_row, prm[P_RHO_OBS], w)
        for c in range(3):
            F[i, c] += w[c]
    if k == TYPE_DRONES and sw[S_KEEP_RIGHT]:
        gx = G[i, 0] - P[i, 0]
        gy = G[i, 1] - P[i, 1]
        h = math.hypot(gx, gy)
        rx = gy / h if h > 0.0 else 1.0
        ry = -gx / h if h > 0.0 else 0.0
        mag = norm3(parts[2, 0], parts[2, 1], parts[2, 2])
        add[0] = mag * rx
        add[1] = mag * ry
        add[2] = 0.0
        if sw[S_KEEP_CLEAR]:
            keep_clear_obstacles(add, rho_row, grad_row, -1, prm[P_RHO_OBS])
            keep_clear_drones(add, i, P, kk, dd, cnt)
        for c in range(3):
            F[i, c] += add[c]


@njit(inline=True)
def stalled_test(i, u, P, G, final, prm, prev_u, hist, calls):
    """(E9) The two stall tests of drone i with U_all ``u`` (before its move), updating their
    memory (the last U_all, the ring of the last OSC_WINDOW positions): the paper's
    |U(t+1) - U(t)| < U_min for a static goal, or ours, less than d from where it was
    OSC_WINDOW calls ago. Returns (stalled, static goal)."""
    px, py, pz = P[i, 0], P[i, 1], P[i, 2]
    W = hist.shape[0]
    slot = calls[i] % W
    qx, qy, qz = hist[slot, i, 0], hist[slot, i, 1], hist[slot, i, 2]
    hist[slot, i, 0] = px
    hist[slot, i, 1] = py
    hist[slot, i, 2] = pz
    calls[i] += 1
    du = abs(u - prev_u[i])
    prev_u[i] = u
    moved = math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
    static = G[i, 0] == final[i, 0] and G[i, 1] == final[i, 1] and G[i, 2] == final[i, 2]
    return (static and du < prm[P_U_MIN]) or moved < prm[P_STEP], static


@njit
def goal_in_sight(oi, of, poly, px, py, pz, gx, gy, gz, clear, spacing):
    """True when every point of the straight segment from (px, py, pz) to (gx, gy, gz) is at
    least ``clear`` from every solid (true 3D): samples at most ``spacing`` apart, each at least
    ``clear`` + half the spacing away (the distance is 1-Lipschitz, so between two samples h apart
    it is at least (c_a + c_b - h) / 2 >= clear)."""
    length = norm3(gx - px, gy - py, gz - pz)
    ns = int(math.ceil(length / spacing)) + 1 if length > 0.0 else 1  # noqa: RUF046 (numba)
    h = length / (ns - 1) if ns > 1 else 0.0
    for s in range(ns):
        t = s / (ns - 1) if ns > 1 else 0.0
        x = px + t * (gx - px)
        y = py + t * (gy - py)
        z = pz + t * (gz - pz)
        for j in range(of.shape[0]):
            c, _, _, _ = clearance_normal_one(oi, of, poly, j, x, y, z)
            if c < clear + 0.5 * h:
                return False
    return True


@njit
def track(i, it, stalled, static, rho_g, P, G, oi, of, poly, prm, sw, hist, stuck, kind,
          obstacle, side, budget, tangent, last_stuck, involved, episode, ep_pos, ev_int, ev_pos,
          ev_obs, count, rho_row, fobs_row, n_near, detected):  # fmt: skip
    """Episodes, escape state and detection of drone i at iteration ``it`` (before its move),
    given its stall tests (:func:`stalled_test`) and distance to its current goal ``rho_g``;
    ``n_near`` its neighbours within rho_rep; ``detected[i]`` is set at a detection when the
    complete escape is on (the planner hands those drones to it). The state and the episode
    table change. Only needed for a drone stuck, in an episode, or stalled away from its goal
    (the step calls it for those alone: a call with many arrays costs reference counts)."""
    step = prm[P_STEP]
    tol = prm[P_TOL]
    m = of.shape[0]
    W = hist.shape[0]
    px, py, pz = P[i, 0], P[i, 1], P[i, 2]
    away = rho_g > tol

    # the episode ends on real progress: arrival, or out of the ball around where it began
    e = episode[i]
    if e >= 0:
        dx = px - ep_pos[i, 0]
        dy = py - ep_pos[i, 1]
        dz = pz - ep_pos[i, 2]
        if rho_g <= tol or dx * dx + dy * dy + dz * dz > prm[P_EP_BALL] ** 2:
            ev_int[e, E_DUR] = it - ev_int[e, E_IT]
            episode[i] = -1

    # escapes that are over
    if stuck[i]:
        budget[i] -= step
        done = rho_g <= tol or budget[i] <= 0.0 or (math.isinf(budget[i]) and not stalled)
        if not done and kind[i] != TYPE_DRONES and kind[i] != KIND_APPROACH:
            gx = G[i, 0] - px
            gy = G[i, 1] - py
            anyinv = False
            allbehind = True
            for j in range(m):
                if involved[i, j]:
                    anyinv = True
                    if (of[j, 0] - px) * gx + (of[j, 1] - py) * gy >= 0.0:
                        allbehind = False
            if anyinv and allbehind:
                done = True
        if done:
            stuck[i] = False
            kind[i] = 0
            obstacle[i] = -1
            tangent[i] = False
            involved[i, :] = False
            hist[:, i, :] = np.nan  # the escape's own path is not judged

    if not (away and stalled and not stuck[i]):
        return
    # detection: classify by the obstacles whose repulsion is not negligible
    big = 0.0
    for j in range(m):
        if rho_row[j] <= prm[P_RHO_OBS]:
            big = max(big, norm3(fobs_row[j, 0], fobs_row[j, 1], fobs_row[j, 2]))
    c = 0
    jbest = -1
    for j in range(m):
        involved[i, j] = False
        if rho_row[j] <= prm[P_RHO_OBS]:
            mag = norm3(fobs_row[j, 0], fobs_row[j, 1], fobs_row[j, 2])
            if mag > 0.0 and mag >= 0.05 * big:
                involved[i, j] = True
                c += 1
                if jbest < 0 or rho_row[j] < rho_row[jbest]:
                    jbest = j
    esc = 0
    approach = False
    if c == 0:
        if n_near > 0:
            k = TYPE_DRONES
            if sw[S_KEEP_RIGHT]:
                esc = ESC_KEEP_RIGHT
            budget[i] = W * step
        elif (not static) or norm3(px - G[i, 0], py - G[i, 1], pz - G[i, 2]) <= 2 * step:
            # a follower echoing its leader's stall (the formation leader is the one counted), or a
            # drone
            # with nothing in range hopping within two steps of a goal its leader's settling
            # moves: not a local minimum
            return
        else:
            k = TYPE_OTHER
    else:
        k = 1 if c == 1 else 2
        obstacle[i] = jbest
        side[i] = _side(i, jbest, P, G, of, involved[i])
        again = (
            (px - last_stuck[i, 0]) ** 2 + (py - last_stuck[i, 1]) ** 2
            + (pz - last_stuck[i, 2]) ** 2 <= prm[P_RHO_OBS] ** 2
        )  # fmt: skip
        tangent[i] = sw[S_TANGENT] != 0 and (k == 1 or (again and sw[S_ESCALATE] != 0))
        if k == 2 and sw[S_WEIGHTED]:
            esc |= ESC_WEIGHTED
        if tangent[i]:
            esc |= ESC_LEFT if side[i] > 0 else ESC_RIGHT
        budget[i] = math.pi * (of[jbest, 2] + prm[P_RHO_OBS])
        # ours, with the complete escape: a drone with a static goal held off it by obstacles
        # while the straight line to it is clear flies that line (the repulsion dropped) for
        # 2 rho_g + 20 d of path; the event keeps its type. Near its goal (within rho_obs) at
        # once; farther, only when stuck again in an open episode and not at a Type 2
        # escalation's first try (the paper's escapes and the escalation come first)
        e = episode[i]
        first_tangent = e < 0 or (ev_int[e, E_ESC] & (ESC_LEFT | ESC_RIGHT)) == 0
        escalating = k == 2 and tangent[i] and first_tangent
        retry = e >= 0 and not escalating
        if (
            sw[S_SUBGOAL]
            and static
            and (rho_g <= prm[P_RHO_OBS] or retry)
            and goal_in_sight(oi, of, poly, px, py, pz, G[i, 0], G[i, 1], G[i, 2],
                              prm[P_CLEAR], step)
        ):  # fmt: skip
            approach = True
            tangent[i] = False
            esc = ESC_APPROACH
            budget[i] = 2.0 * rho_g + 20.0 * step
    stuck[i] = True
    if sw[S_SUBGOAL] and not approach:
        detected[i] = True  # the complete escape (skyform.apf.subgoal) is told of every detection
    last_stuck[i, 0] = px
    last_stuck[i, 1] = py
    last_stuck[i, 2] = pz
    kind[i] = KIND_APPROACH if approach else k
    if esc == 0:
        budget[i] = math.inf  # nothing will get it out: stuck until it moves on by itself
    # the episode: a new one, or one more detection of the open one
    e = episode[i]
    if e >= 0:
        ev_int[e, E_DET] += 1
        ev_int[e, E_ESC] |= esc
        return
    e = count[0]
    count[0] += 1
    episode[i] = e
    ep_pos[i, 0] = px
    ep_pos[i, 1] = py
    ep_pos[i, 2] = pz
    ev_int[e, E_IT] = it
    ev_int[e, E_DRONE] = i
    ev_int[e, E_TYPE] = k
    ev_int[e, E_ESC] = esc
    ev_int[e, E_DUR] = -1
    ev_int[e, E_DET] = 1
    ev_pos[e, 0] = px
    ev_pos[e, 1] = py
    ev_pos[e, 2] = pz
    for j in range(m):
        ev_obs[e, j] = involved[i, j]
