"""Plain-Python scalar references of the paper's formulas: one drone, one term, no numpy.

Written straight from the paper's equations so that the vectorised code can be checked against
an independent transcription. Used only by the tests (and the step-time benchmark).
"""

from __future__ import annotations

import math

INF = math.inf


def rho_cylinder(p, x, y, r, h):
    X, Y, Z = p
    if Z > h:
        return INF
    return math.sqrt((X - x) ** 2 + (Y - y) ** 2) - r


def rho_cone(p, x, y, r, h):
    X, Y, Z = p
    if Z > h:
        return INF
    return math.sqrt((X - x) ** 2 + (Y - y) ** 2) - (h - Z) / h * r


def grad_rho(p, x, y, r, h, cone):
    X, Y, Z = p
    if Z > h:
        return (0.0, 0.0, 0.0)
    d = math.sqrt((X - x) ** 2 + (Y - y) ** 2)
    return ((X - x) / d, (Y - y) / d, (r / h) if cone else 0.0)


def _seg_dist(px, py, ax, ay, bx, by):
    """Distance from (px, py) to the segment a-b, and the closest point."""
    ux, uy = bx - ax, by - ay
    t = ((px - ax) * ux + (py - ay) * uy) / (ux * ux + uy * uy)
    t = min(max(t, 0.0), 1.0)
    cx, cy = ax + t * ux, ay + t * uy
    return math.hypot(px - cx, py - cy), (cx, cy)


def _inside_polygon(px, py, verts):
    """Inside or on a convex counter-clockwise polygon: left of (or on) every edge."""
    k = len(verts)
    for e in range(k):
        (ax, ay), (bx, by) = verts[e], verts[(e + 1) % k]
        if (bx - ax) * (py - ay) - (by - ay) * (px - ax) < 0:
            return False
    return True


def rho_prism(p, verts, h):
    """The prism's paper distance: at Z <= h the horizontal distance from (X, Y) to the polygon's
    boundary, negative inside; inf above the top."""
    X, Y, Z = p
    if Z > h:
        return INF
    k = len(verts)
    d = min(_seg_dist(X, Y, *verts[e], *verts[(e + 1) % k])[0] for e in range(k))
    return -d if _inside_polygon(X, Y, verts) else d


def grad_rho_prism(p, verts, h):
    """d rho / dX of :func:`rho_prism`: outside, the unit vector from the closest boundary point;
    inside, the outward normal of the nearest edge; 0 above the top."""
    X, Y, Z = p
    if Z > h:
        return (0.0, 0.0, 0.0)
    k = len(verts)
    best = min(
        ((*_seg_dist(X, Y, *verts[e], *verts[(e + 1) % k]), e) for e in range(k)),
        key=lambda t: t[0],
    )
    d, (cx, cy), e = best
    if _inside_polygon(X, Y, verts):
        (ax, ay), (bx, by) = verts[e], verts[(e + 1) % k]
        ln = math.hypot(bx - ax, by - ay)
        return ((by - ay) / ln, -(bx - ax) / ln, 0.0)
    return ((X - cx) / d, (Y - cy) / d, 0.0)


def rho_goal(p, g):
    return math.sqrt(sum((a - b) ** 2 for a, b in zip(p, g, strict=True)))


def grad_rho_goal(p, g):
    rg = rho_goal(p, g)
    return tuple((a - b) / rg for a, b in zip(p, g, strict=True))


def u_att(p, g, k_att, m):
    return 0.5 * k_att * rho_goal(p, g) ** m


def f_att(p, g, k_att, m):
    # F = -dU/dX = -(m/2) K_att rho_g^(m-1) d rho_g / dX  (m = 2: -K_att rho_g d rho_g / dX)
    rg = rho_goal(p, g)
    if rg == 0:
        return (0.0, 0.0, 0.0)  # at the goal (m >= 1: rho_g^(m-1) d rho_g/dX -> 0 for m > 1)
    gg = grad_rho_goal(p, g)
    return tuple(-(m / 2) * k_att * rg ** (m - 1) * c for c in gg)


def u_obs_traditional(rho, k_obs, rho0):
    if 0 < rho <= rho0:
        return 0.5 * k_obs * (1 / rho - 1 / rho0) ** 2
    return 0.0


def f_obs_traditional(rho, grad, k_obs, rho0):
    if 0 < rho <= rho0:
        c = k_obs * (1 / rho - 1 / rho0) * (1 / rho**2)
        return tuple(c * v for v in grad)
    return (0.0, 0.0, 0.0)


def u_obs_improved(rho, rg, k_obs, rho0, re):
    if 0 < rho <= rho0:
        return 0.5 * k_obs * (1 / rho - 1 / rho0) ** 2 * rg**re
    return 0.0


def f_obs_improved(rho, grad, rg, grad_g, k_obs, rho0, re):
    if not (0 < rho <= rho0):
        return (0.0, 0.0, 0.0)
    f1 = tuple(k_obs * (1 / rho - 1 / rho0) * rg**re / rho**2 * v for v in grad)
    if rg == 0:  # at the goal d rho_g/dX is undefined: the term is taken as 0
        return f1
    f2 = tuple(-re / 2 * k_obs * (1 / rho - 1 / rho0) ** 2 * rg ** (re - 1) * v for v in grad_g)
    return tuple(a + b for a, b in zip(f1, f2, strict=True))


def u_rep(pi, pk, k_rep, rho_rep):
    r = rho_goal(pi, pk)
    if 0 < r <= rho_rep:
        return 0.5 * k_rep * (1 / r - 1 / rho_rep) ** 2
    return 0.0


def f_rep(pi, pk, k_rep, rho_rep):
    r = rho_goal(pi, pk)
    if 0 < r <= rho_rep:
        c = k_rep * (1 / r - 1 / rho_rep) / r**2
        return tuple(c * (a - b) / r for a, b in zip(pi, pk, strict=True))
    return (0.0, 0.0, 0.0)


def total(i, positions, goals, obstacles, prm, method):
    """U_all^i and F_all^i for drone i, summing the scalar terms above. ``obstacles``: tuples
    (kind, x, y, r, h) for cylinders and cones, ("prism", [(x, y), ...], h) for prisms."""
    p, g = positions[i], goals[i]
    u = u_att(p, g, prm["k_att"], prm["m"])
    f = list(f_att(p, g, prm["k_att"], prm["m"]))
    rg = rho_goal(p, g)
    gg = grad_rho_goal(p, g) if rg > 0 else (0.0, 0.0, 0.0)
    for spec in obstacles:
        if spec[0] == "prism":
            _, verts, h = spec
            rho, grad = rho_prism(p, verts, h), grad_rho_prism(p, verts, h)
        else:
            kind, x, y, r, h = spec
            cone = kind == "cone"
            rho = (rho_cone if cone else rho_cylinder)(p, x, y, r, h)
            grad = grad_rho(p, x, y, r, h, cone)
        if method == "traditional":
            u += u_obs_traditional(rho, prm["k_obs"], prm["rho_obs"])
            fo = f_obs_traditional(rho, grad, prm["k_obs"], prm["rho_obs"])
        else:
            u += u_obs_improved(rho, rg, prm["k_obs"], prm["rho_obs"], prm["re"])
            fo = f_obs_improved(rho, grad, rg, gg, prm["k_obs"], prm["rho_obs"], prm["re"])
        f = [a + b for a, b in zip(f, fo, strict=True)]
    for k, q in enumerate(positions):
        if k == i:
            continue
        u += u_rep(p, q, prm["k_rep"], prm["rho_rep"])
        f = [a + b for a, b in zip(f, f_rep(p, q, prm["k_rep"], prm["rho_rep"]), strict=True)]
    return u, tuple(f)
