"""The planner's compiled iteration: the paper's five-step loop for all drones, no Python per drone.

One iteration (:func:`iterate`):

1. bin the drones into a cell grid (:mod:`skyform.geometry.neighbours`);
2. **leaders**: each leader's net force (E4 + E5/E7 + E6, :func:`drone_force`) at the positions
   the iteration starts from, its local-minimum tracking and escape (:mod:`skyform.apf.minima`),
   then
   every leader moves one step d along its force (:func:`move`, the guard inside it);
3. the followers' goals from their leaders' new positions (E8);
4. **followers**: the same against the positions after the formation leaders moved, then all move
at once;
5. the **motion filter** hook: ``P0`` holds P(t), ``P`` the desired P(t + 1) of every drone (both
   groups); a filter (the safety layer) may change ``P`` here, before the iteration commits;
6. commit: path lengths from the displacements.

:func:`run` repeats :func:`iterate` until every drone has arrived, ``t_max`` is reached, a given
number of iterations was done, or the episode table may fill up (then the caller makes room and
calls again).
"""

from __future__ import annotations

import math

from skyform.apf.kernels import (
    P_CATCHUP,
    P_CU_RATE,
    P_RHO_REP,
    P_STEP,
    P_TOL,
    S_CATCHUP,
    S_GOAL_SCALED,
    S_GUARD,
    drone_force,
    norm3,
)
from skyform.apf.minima import escape_add, stalled_test, track
from skyform.core.jit import njit
from skyform.geometry.neighbours import verlet_build
from skyform.geometry.obstacles import inside_one
from skyform.safety.layer import filter_step

# stats columns per iteration
ST_MIN_SEP, ST_PAIRS, ST_ACTIVE = 0, 1, 2


@njit
def inside_any(oi, of, poly, X, Y, Z):
    for j in range(oi.shape[0]):
        # outside the bounding cylinder (x, y, r, h): outside (without the call)
        dx = X - of[j, 0]
        dy = Y - of[j, 1]
        if Z < 0.0 or Z > of[j, 3] or dx * dx + dy * dy > of[j, 2] * of[j, 2]:
            continue
        if inside_one(oi, of, poly, j, X, Y, Z):
            return True
    return False


@njit
def catch_up_extra(reach, extra0, step, k_max, rate, free=True):
    """Ours, the follower catch-up: the length a follower adds to its step d this iteration [m].

    ``reach`` is how far along the step's direction the point nearest the slot lies, ``extra0``
    what the follower added last iteration; e = reach - d is what lies beyond a plain step.
    The extra length u aims at the braking law sqrt(delta^2 / 4 + 2 delta e) - delta / 2, the
    u from which slowing down by delta = ``rate`` d per iteration covers exactly e
    (u + (u - delta) + ... = e for u a multiple of delta), so it stops adding as it arrives;
    u changes by at most delta per iteration (the step length, hence the timed speed, changes
    smoothly), never exceeds e (no overshoot past the slot) and lies in [0, (k_max - 1) d].
    Not ``free`` (the follower is escaping a local minimum), u only falls, by delta per
    iteration."""
    e = reach - step
    if e <= 0.0:
        return 0.0
    delta = rate * step
    want = min(
        math.sqrt(0.25 * delta * delta + 2.0 * delta * e) - 0.5 * delta, (k_max - 1.0) * step
    )
    if not free:
        want = 0.0
    u = min(max(want, extra0 - delta), extra0 + delta)
    return max(0.0, min(u, e))


@njit
def move(i, fx, fy, fz, P, G, final, oi, of, poly, prm, guard, catch_up, extra, counters):
    """Drone i's step: d along the force (fx, fy, fz), landing exactly on a static goal within a
    step when the force points toward it (or vanishes); then the guard (ours): a step ending below
    the ground is lifted to z = 0, and one ending inside or on a solid slides (its horizontal
    part, else its vertical part) or is not taken. Writes P[i].

    Catch-up (ours, ``catch_up`` > 1, followers only): the step is d + u along the force,
    u = :func:`catch_up_extra` (``extra[i]`` holds last iteration's u and receives this one's)."""
    step = prm[P_STEP]
    bx, by, bz = P[i, 0], P[i, 1], P[i, 2]
    norm = norm3(fx, fy, fz)
    moving = norm > 0.0 and norm < math.inf
    if moving:
        s = step / norm
        mx, my, mz = fx * s, fy * s, fz * s
    else:
        mx, my, mz = 0.0, 0.0, 0.0
    dx, dy, dz = bx - G[i, 0], by - G[i, 1], bz - G[i, 2]
    rho_g = norm3(dx, dy, dz)
    static = G[i, 0] == final[i, 0] and G[i, 1] == final[i, 1] and G[i, 2] == final[i, 2]
    if catch_up > 1.0:
        u = 0.0
        if moving:
            # how far along the force the point of its line nearest the slot lies
            reach = -(fx * dx + fy * dy + fz * dz) / norm
            u = catch_up_extra(reach, extra[i, 0], step, catch_up, prm[P_CU_RATE],
                               extra[i, 1] != 0.0)  # fmt: skip
        extra[i, 0] = u
        if u > 0.0:
            k = 1.0 + u / step
            mx, my, mz = mx * k, my * k, mz * k
    if rho_g <= step and static:
        # toward the goal: the cosine of unit vectors (a dot product of the raw vectors underflows
        # to 0 near a goal with m > 2: F_att ~ rho_g^(m-1))
        ux, uy, uz = fx / norm, fy / norm, fz / norm
        cos = ux * (-dx / rho_g) + uy * (-dy / rho_g) + uz * (-dz / rho_g) if rho_g > 0.0 else 0.0
        toward = moving and cos > 0.0
        if toward or not moving:
            mx, my, mz = -dx, -dy, -dz
    qx, qy, qz = bx + mx, by + my, bz + mz
    if guard:
        if qz < 0.0:
            qz = 0.0
        if inside_any(oi, of, poly, qx, qy, qz):
            sx, sy, sz = qx - bx, qy - by, qz - bz
            tx, ty, tz = bx + sx, by + sy, max(bz, 0.0)  # the horizontal part
            if inside_any(oi, of, poly, tx, ty, tz):
                tx, ty, tz = bx, by, max(bz + sz, 0.0)  # the vertical part
                if inside_any(oi, of, poly, tx, ty, tz):
                    tx, ty, tz = bx, by, bz  # stay (the starting point is outside)
            qx, qy, qz = tx, ty, tz
            counters[0] += 1
    P[i, 0] = qx
    P[i, 1] = qy
    P[i, 2] = qz


@njit
def _pass(group, followers_pass, it, P, G, final, is_leader, geo, prm, sw, grid, ms, ev, scr, st):
    # every array out of its tuple once per pass (not per drone: see kernels.drone_force)
    oi, of, poly = geo
    cells, head, order, nb, nbc = grid
    kk, dd, rho_row, grad_row, fobs_row, parts, F = (
        scr[0], scr[1], scr[2], scr[3], scr[4], scr[5], scr[6],
    )  # fmt: skip
    counters = scr[8]
    (prev_u, hist, calls, stuck, kind, obstacle, side, budget, tangent, last_stuck, involved,
     episode, ep_pos, detected) = ms  # fmt: skip
    ev_int, ev_pos, ev_obs, count = ev
    goal_scaled = sw[S_GOAL_SCALED] != 0
    tol = prm[P_TOL]
    for t in range(group.shape[0]):
        i = group[t]
        u, rho_g, cnt, active = drone_force(
            i, P, G, oi, of, poly, prm, goal_scaled, cells, head, order, nb, nbc, kk, dd,
            rho_row, grad_row, fobs_row, parts,
        )  # fmt: skip
        st[ST_PAIRS] += cnt
        st[ST_ACTIVE] += active
        for s in range(cnt):  # the smallest pair distance at the iteration's start
            if not followers_pass or not is_leader[kk[s]]:
                st[ST_MIN_SEP] = min(st[ST_MIN_SEP], dd[s])
        stalled, static = stalled_test(i, u, P, G, final, prm, prev_u, hist, calls)
        if stuck[i] or episode[i] >= 0 or (stalled and rho_g > tol):
            track(i, it, stalled, static, rho_g, P, G, oi, of, poly, prm, sw, hist, stuck, kind,
                  obstacle, side, budget, tangent, last_stuck, involved, episode, ep_pos, ev_int,
                  ev_pos, ev_obs, count, rho_row, fobs_row, cnt, detected)  # fmt: skip
            if detected[i]:  # for the complete escape (Planner, skyform.apf.subgoal)
                counters[4] += 1
        F[i, 0], F[i, 1], F[i, 2] = parts[3, 0], parts[3, 1], parts[3, 2]
        # the catch-up may not grow while an escape is under way (it would amplify the escape)
        scr[9][i, 1] = 0.0 if stuck[i] else 1.0
        if stuck[i]:
            escape_add(i, P, G, oi, of, poly, prm, sw, stuck, kind, obstacle, side, tangent,
                       rho_row, grad_row, fobs_row, parts, kk, dd, cnt, F)  # fmt: skip
    guard = sw[S_GUARD] != 0
    # the catch-up (ours) for followers only: a leader's or an independent drone's goal is fixed
    catch_up = prm[P_CATCHUP] if sw[S_CATCHUP] != 0 and followers_pass else 1.0
    extra = scr[9]
    for t in range(group.shape[0]):
        i = group[t]
        move(i, F[i, 0], F[i, 1], F[i, 2], P, G, final, oi, of, poly, prm, guard, catch_up,
             extra, counters)  # fmt: skip


@njit
def no_filter(P0, P):
    """The motion filter that changes nothing (the hook with the safety layer off)."""
    return None


@njit
def motion_filter(P0, P, G, geo, grid, scr, rmax, lay, is_leader):
    """The motion filter hook: with ``lay = (lprm, held, counters, *verlet)``, ``lprm`` =
    [on, D, C, sz] (the limits with the planning margin, the downwash ellipsoid's vertical
    scale), the safety layer
    (:func:`skyform.safety.layer.filter_step`, the desired steps as the intent, the current goals
    ``G`` cutting the anticipation's horizon, held-back turns)
    replaces the desired P(t + 1) in ``P`` by safe next positions, its constraint pairs from the
    step's own neighbour lists (valid within ``rmax`` = rho_rep at P(t)); off, nothing."""
    lprm, held, counters, aref, abi, abk, ameta = lay
    if lprm[0] != 0.0:
        oi, of, poly = geo
        filter_step(P0, P, G, False, True, lprm[1], lprm[2], oi, of, poly, True, True, held,
                    counters, grid, scr[0], scr[1], rmax, aref, abi, abk, ameta,
                    is_leader, lprm[3])  # fmt: skip
    else:
        no_filter(P0, P)


@njit
def propose(it, P, P0, G, final, leader_of, offsets, leaders, followers, is_leader, geo, prm, sw,
            grid, cell, ms, ev, scr, st):  # fmt: skip
    """Steps 1-4 of one iteration: copies P(t) into ``P0`` and leaves the desired P(t + 1) of
    every drone in ``P`` (the guard applied), uncommitted. ``st`` (3,) receives the smallest pair
    distance at the start (inf: none within rho_rep), the neighbour count (each pair seen from
    both sides) and the active drone-obstacle entries."""
    counters = scr[8]
    if counters[1] >= counters[2]:  # the Verlet lists are K iterations old: rebuild
        verlet_build(P, cell, grid, scr[0], scr[1])
        counters[1] = 0
        counters[3] += 1
    counters[1] += 1
    n = P.shape[0]
    for i in range(n):
        for c in range(3):
            P0[i, c] = P[i, c]
    st[0] = math.inf
    st[1] = 0.0
    st[2] = 0.0
    _pass(leaders, False, it, P, G, final, is_leader, geo, prm, sw, grid, ms, ev, scr, st)
    if followers.shape[0]:
        for t in range(followers.shape[0]):
            i = followers[t]
            ld = leader_of[i]
            for c in range(3):
                G[i, c] = P[ld, c] + offsets[i, c]
        _pass(followers, True, it, P, G, final, is_leader, geo, prm, sw, grid, ms, ev, scr, st)


@njit
def commit(P, P0, path_len):
    """Step 6: path lengths from the committed displacements P(t + 1) - P(t)."""
    for i in range(P.shape[0]):
        path_len[i] += norm3(P[i, 0] - P0[i, 0], P[i, 1] - P0[i, 1], P[i, 2] - P0[i, 2])


@njit
def iterate(it, P, P0, G, final, leader_of, offsets, leaders, followers, is_leader, path_len,
            geo, prm, sw, grid, cell, ms, ev, scr, lay, st):  # fmt: skip
    """One iteration of the five-step loop (see the module's docstring): :func:`propose`, the
    motion filter hook (:func:`motion_filter`, ``lay``), :func:`commit`. ``st`` as in
    :func:`propose`."""
    propose(it, P, P0, G, final, leader_of, offsets, leaders, followers, is_leader, geo, prm, sw,
            grid, cell, ms, ev, scr, st)  # fmt: skip
    # motion filter hook: P0 = P(t), P = desired P(t + 1) of all drones (see the docstring)
    motion_filter(P0, P, G, geo, grid, scr, prm[P_RHO_REP], lay, is_leader)
    commit(P, P0, path_len)


@njit
def ready(it, t_max, P, final, prm, ev):
    """Whether :func:`run` would do another iteration: -1 yes, else its status (1 all arrived,
    2 t_max, 3 the episode table needs room)."""
    if all_arrived(P, final, prm[P_TOL]):
        return 1
    if it >= t_max:
        return 2
    if ev[3][0] + P.shape[0] > ev[0].shape[0]:
        return 3
    return -1


@njit
def all_arrived(P, final, tol):
    for i in range(P.shape[0]):
        if norm3(P[i, 0] - final[i, 0], P[i, 1] - final[i, 1], P[i, 2] - final[i, 2]) > tol:
            return False
    return True


@njit
def run(it, t_max, k, traj, min_sep, stats, P, P0, G, final, leader_of, offsets, leaders,
        followers, is_leader, path_len, geo, prm, sw, grid, cell, ms, ev, scr, lay):  # fmt: skip
    """Up to ``k`` iterations from iteration ``it``; records P into ``traj[it + 1]`` (when ``traj``
    has rows), the smallest pair distance into ``min_sep[it]`` and the stats into ``stats[it]``.
    Returns (iteration reached, status): 0 = k done, 1 = all arrived, 2 = t_max, 3 = the
    episode table needs room, 4 = drones were just detected stuck and the complete escape is on
    (the caller hands them to :class:`skyform.apf.subgoal.SubgoalEscape`, clears the flags and calls
    again)."""
    n = P.shape[0]
    ev_int, count = ev[0], ev[3]
    done = 0
    record = traj.shape[0] > 0
    while True:
        if all_arrived(P, final, prm[P_TOL]):
            return it, 1
        if it >= t_max:
            return it, 2
        if done >= k:
            return it, 0
        if count[0] + n > ev_int.shape[0]:
            return it, 3
        if scr[8][4] > 0:
            return it, 4
        st = stats[it] if stats.shape[0] > it else scr[7]
        iterate(it, P, P0, G, final, leader_of, offsets, leaders, followers, is_leader,
                path_len, geo, prm, sw, grid, cell, ms, ev, scr, lay, st)  # fmt: skip
        if min_sep.shape[0] > it:
            min_sep[it] = st[0]
        it += 1
        done += 1
        if record:
            for i in range(n):
                for c in range(3):
                    traj[it, i, c] = P[i, c]
