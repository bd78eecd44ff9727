"""Hypothesis strategies that build *valid* scenario dicts (fed to ``scenario_from_data``).

The generator is built so that almost everything it draws passes validation, keeping the filter
rate low:

* goals (independent drones) and formation slots sit on a grid whose spacing is at least
  ``rho_rep`` (plus a margin that also absorbs a per-drone jitter), so no two goals are closer
  than ``rho_rep``;
* starts sit on their own grid with a spacing of at least 1 cm (>> ``SAME_POINT``), lifted so that
  every start and goal (a follower's defaulted start and its slot included) has z >= 0;
* an obstacle whose solid contains a start or a goal is dropped rather than filtered.

Parameters are drawn anywhere in the ranges ``skyform.core.params.Params`` documents, with the
paper's
table and a few typical values mixed in so both the extremes and ordinary shows are covered.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from skyform.core.formation import slot_offsets
from skyform.core.params import Params
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, clearance
from skyform.scenario.load import scenario_from_data
from skyform.scenario.model import MAX_COORD, MIN_OBSTACLE_SIZE, StopSpec

MAX_TEST_DRONES = 60
MAX_TEST_OBSTACLES = 10


def ranged(lo, hi, *, default, typical=None, exclude_min=False, exclude_max=False):
    """A float anywhere in [lo, hi] (hypothesis favours the ends), the default, or typical."""
    full = st.floats(lo, hi, exclude_min=exclude_min, exclude_max=exclude_max, allow_nan=False)
    opts = [st.just(default), full]
    if typical is not None:
        opts.append(st.floats(*typical, allow_nan=False))
    return st.one_of(*opts)


def documented(model, name: str, typical=None):
    """A float anywhere in the range ``model`` documents for field ``name`` (its ge/gt/le/lt),
    so the strategy follows the library when a bound changes."""
    f = model.model_fields[name]
    b = {}
    for meta in f.metadata:
        for k in ("ge", "gt", "le", "lt"):
            if getattr(meta, k, None) is not None:
                b[k] = getattr(meta, k)
    lo = b.get("ge", b.get("gt"))
    hi = b.get("le", b.get("lt"))
    return ranged(
        lo, hi, default=f.default, typical=typical, exclude_min="gt" in b, exclude_max="lt" in b
    )


@st.composite
def params(draw) -> dict:
    """A ``params`` mapping anywhere in the documented ranges (see skyform.core.params.Params)."""
    typical = {
        "k_att": (0.1, 10),
        "k_obs": (0, 100),
        "k_rep": (0, 100),
        "rho_obs": (0.5, 10),
        "rho_rep": (0.5, 10),
        "step": (0.01, 1),
        "re": None,
        "m": None,
        "u_min": (1e-6, 1),
    }
    out = {k: draw(documented(Params, k, t)) for k, t in typical.items()}
    for k in ("escape", "weighted", "goal_scaled"):
        out[k] = draw(st.booleans())
    return out


def _grid(draw, n: int, spacing: float, label: str) -> np.ndarray:
    """n distinct cells of a small 3D grid (a flat layer or a block), times ``spacing``."""
    flat = draw(st.booleans())
    side = math.ceil(math.sqrt(n)) if flat else math.ceil(n ** (1 / 3))
    nz = 1 if flat else side
    cells = np.array(
        [(i, j, k) for k in range(nz) for j in range(side) for i in range(side)], dtype=float
    )
    order = draw(st.permutations(range(len(cells))))
    return cells[list(order[:n])] * spacing


def _place(draw, rel: np.ndarray, label: str) -> np.ndarray:
    """Translate the points ``rel`` (k, 3) so that all of them lie within +-MAX_COORD and at or
    above the ground: near the origin and low most of the time, anywhere some of the time."""
    lo, hi = rel.min(axis=0), rel.max(axis=0)
    room = MAX_COORD - (hi - lo)
    ox = draw(st.one_of(st.floats(-200, 200), st.floats(-MAX_COORD, room[0])))
    oy = draw(st.one_of(st.floats(-200, 200), st.floats(-MAX_COORD, room[1])))
    oz = draw(st.one_of(st.just(0.0), st.floats(0, 50), st.floats(0, room[2])))
    box = np.array([min(ox, room[0]), min(oy, room[1]), min(oz, room[2])])
    return rel - lo + box


@st.composite
def obstacles(draw, points: np.ndarray, scale: float) -> list[dict]:
    """0..10 cylinders and cones around ``points``; any whose solid holds a point is dropped."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 2 * scale
    k = draw(st.integers(0, MAX_TEST_OBSTACLES))
    out = []
    for _ in range(k):
        kind = draw(st.sampled_from(["cylinder", "cone"]))
        x = draw(st.floats(lo[0] - pad, hi[0] + pad))
        y = draw(st.floats(lo[1] - pad, hi[1] + pad))
        radius = draw(
            st.one_of(
                st.floats(max(0.1 * scale, MIN_OBSTACLE_SIZE), 2 * scale),
                st.floats(MIN_OBSTACLE_SIZE, 1e4),
            )
        )
        height = draw(
            st.one_of(
                st.floats(0.5 * scale, min(hi[2] + 2 * scale, 1e4)),
                st.floats(MIN_OBSTACLE_SIZE, 1e4),
            )
        )
        if abs(x) > MAX_COORD or abs(y) > MAX_COORD:
            continue
        cls = Cylinder if kind == "cylinder" else Cone
        if (clearance(points, ObstacleArrays.of([cls(x, y, radius, height)])) > 0).all():
            out.append({"type": kind, "x": x, "y": y, "radius": radius, "height": height})
    return out


@st.composite
def scenario_data(draw, max_drones: int = MAX_TEST_DRONES, max_iterations: int = 40) -> dict:
    """A scenario dict that is valid by construction (nearly always; see the module doc)."""
    prm = draw(params())
    n = draw(st.integers(1, max_drones))
    formation = draw(st.booleans())  # n = 1: a leader without followers
    rho_rep = prm["rho_rep"]
    # Goal spacing: >= rho_rep (1 % margin for rounding) and >= 1 cm so goals stay resolvable.
    margin = draw(st.floats(0.02, 1.0))
    spacing = max(rho_rep, 0.01) * (1 + margin)
    # jitter per axis keeps every pair >= spacing - 2 sqrt(3) jitter >= rho_rep (1 % to spare)
    jit = (spacing - max(rho_rep, 0.01) * 1.01) / (2 * math.sqrt(3))
    start_spacing = draw(st.one_of(st.floats(0.01, 2 * spacing), st.just(spacing)))
    offs = _grid(draw, n, spacing, "goals")
    if jit > 0:
        js = draw(st.lists(st.floats(-jit, jit), min_size=3 * n, max_size=3 * n))
        offs = offs + np.array(js).reshape(n, 3)
    starts_rel = _grid(draw, n, start_spacing, "starts")
    stop = {
        "goal_tolerance": draw(documented(StopSpec, "goal_tolerance", (0.01, 1))),
        "max_iterations": draw(st.integers(1, max_iterations)),
    }
    data: dict = {"name": "prop", "params": prm, "stop": stop}
    if draw(st.booleans()):
        data["method"] = draw(st.sampled_from(["traditional", "improved"]))
    if formation:
        # the formation leader takes the first cell; the followers' slots are the others relative
        # to it
        slots = offs[1:] - offs[0]
        l = np.linalg.norm(slots, axis=1)
        beta = np.degrees(np.arcsin(np.clip(-slots[:, 2] / l, -1, 1)))
        alpha = np.degrees(np.arctan2(-slots[:, 1], -slots[:, 0]))
        back = np.vstack([np.zeros((1, 3)), slot_offsets(l, alpha, beta)])  # as validation does
        goals = _place(draw, back, "goal")
        own = draw(st.lists(st.booleans(), min_size=n - 1, max_size=n - 1))
        # defaulted starts are the slots at the formation leader's start; explicit ones come from a
        # grid
        starts = _place(draw, np.vstack([back, starts_rel]), "start")
        starts, grid = starts[:n], starts[n:]
        # an explicit start is kept only if it is >= 1 cm from every slot at the formation leader's
        # start
        # (the defaulted starts), so that no two starts coincide
        for i in range(1, n):
            if own[i - 1] and np.linalg.norm(starts - grid[i], axis=1).min() >= 0.01:
                starts[i] = grid[i]
            else:
                own[i - 1] = False
        data["leader"] = {"start": starts[0].tolist(), "goal": goals[0].tolist()}
        data["followers"] = [
            {"l": float(l[i - 1]), "alpha_deg": float(alpha[i - 1]), "beta_deg": float(beta[i - 1])}
            | ({"start": starts[i].tolist()} if own[i - 1] else {})
            for i in range(1, n)
        ]
    else:
        goals = _place(draw, offs, "goal")
        starts = _place(draw, starts_rel, "start")
        data["drones"] = [
            {"start": starts[i].tolist(), "goal": goals[i].tolist()} for i in range(n)
        ]
    points = np.vstack([starts, goals])
    scale = max(prm["rho_obs"], spacing, 1.0)
    data["obstacles"] = draw(obstacles(points, min(scale, 1e3)))
    # the limits the starts and goals keep (closer ones are refused): the defaults
    # where they hold, else just below what was drawn
    near = min(_closest(starts), _closest(goals))
    limits = {}
    if near < 2.0:
        limits["min_distance"] = 0.99 * near
    if data["obstacles"]:
        obs = ObstacleArrays.of(
            [
                (Cylinder if o["type"] == "cylinder" else Cone)(
                    o["x"], o["y"], o["radius"], o["height"]
                )
                for o in data["obstacles"]
            ]
        )
        c = float(clearance(points, obs).min())
        if c < 0.2:
            limits["min_clearance"] = 0.99 * c
    if limits:
        data["limits"] = limits
    return data


# --- small scenarios built to hit obstacles (the guard, the escapes, re-counting) -----------
@st.composite
def obstacle_course(draw, max_drones: int = 4, escapes_off: bool = False) -> dict:
    """1..max_drones independent drones (or a small formation) flying a few hundred iterations
    through 1..4 cylinders and cones placed on their straight paths: some beside the line
    (tangent and weighted escapes), some just below a drone's height with its goal low beside
    the obstacle (the drone comes down onto the lid: the guard slides it). Valid by
    construction: obstacles holding a start or a goal are dropped."""
    step = draw(st.one_of(st.sampled_from([0.1, 0.25, 0.5]), st.floats(0.05, 0.6)))
    rho = draw(st.one_of(st.just(3.0), st.floats(1.0, 4.0)))
    prm = {
        "step": step,
        "rho_obs": rho,
        "rho_rep": rho,
        "k_obs": draw(st.one_of(st.just(20.0), st.floats(1.0, 60.0))),
        "escape": draw(st.booleans()),
        "weighted": draw(st.booleans()),
        "goal_scaled": draw(st.booleans()),
        # the guard and the escapes are what a course tests: the safety layer (which would act
        # first) is off; its own guarantees are tests/test_separation.py's
        "safety": False,
    }
    if escapes_off:
        prm |= {"escape": False, "weighted": False}
    n = draw(st.integers(1, max_drones))
    formation = n > 1 and draw(st.booleans())
    length = draw(st.floats(6.0, 16.0))
    lane = rho * 1.2
    z0 = draw(st.floats(0.5, 8.0))
    starts = np.array([[0.0, i * lane, z0] for i in range(n)])
    dz = draw(st.one_of(st.floats(-6.0, -0.5), st.floats(-6.0, 1.0)))
    goals = starts + np.array([length, 0.0, 0.0])
    goals[:, 2] = np.maximum(z0 + dz, 0.0)
    # (rounded: a goal a denormal away from a lane would test float underflow, not the guard)
    goals[:, 1] += round(draw(st.floats(-1.0, 1.0)), 3)
    k = draw(st.integers(1, 4))
    obs = []
    for _ in range(k):
        i = draw(st.integers(0, n - 1))
        t = draw(st.floats(0.2, 0.8))
        c = starts[i] + t * (goals[i] - starts[i])
        radius = draw(st.floats(0.3, 2.5))
        lid = draw(st.sampled_from([True, True, False]))
        # a lid is a cylinder's, under the line (a cone's top is a point); walls beside it too
        off = draw(st.floats(-0.6, 0.6) if lid else st.floats(-1.3, 1.3)) * radius
        kind = "cylinder" if lid else draw(st.sampled_from(["cylinder", "cone"]))
        # a lid just below the drone's line there (it descends onto it), or a tall wall
        height = max(0.2, c[2] - draw(st.floats(0.0, 0.4))) if lid else c[2] + 5.0
        obs.append({"type": kind, "x": c[0], "y": c[1] + off, "radius": radius, "height": height})
    data: dict = {
        "name": "course",
        "params": prm,
        "stop": {"goal_tolerance": 0.1, "max_iterations": draw(st.integers(150, 400))},
        # lanes and slots are >= rho apart and obstacles keep off starts and goals (below), so
        # these limits make every drawn course valid input (the layer that keeps them is off)
        "limits": {"min_distance": min(2.0, rho), "min_clearance": 0.0},
    }
    if formation:
        # the formation leader in lane 0; followers behind it at distinct slots l >= 1.2 rho apart
        data["leader"] = {"start": starts[0].tolist(), "goal": goals[0].tolist()}
        data["followers"] = [
            {"l": float(lane * i), "alpha_deg": float(draw(st.sampled_from([0, 90, -90, 45])))}
            for i in range(1, n)
        ]
    else:
        data["drones"] = [
            {"start": starts[i].tolist(), "goal": goals[i].tolist()} for i in range(n)
        ]
    setup = scenario_from_data(data).setup()  # where the followers' starts and slots are
    pts = np.vstack([setup.starts, setup.goals])
    keep = []
    for o in obs:
        cls = Cylinder if o["type"] == "cylinder" else Cone
        solid = ObstacleArrays.of([cls(o["x"], o["y"], o["radius"], o["height"])])
        if (clearance(pts, solid) > 1e-6).all():
            keep.append(o)
    data["obstacles"] = keep
    return data


def _closest(p: np.ndarray) -> float:
    if p.shape[0] < 2:
        return math.inf
    from scipy.spatial import KDTree

    return float(KDTree(p).query(p, k=2)[0][:, 1].min())
