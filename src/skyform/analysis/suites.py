"""Scenario generators: the ``compare`` suites and the large formations of the benchmarks.

Every generator takes a seed and draws from its own ``numpy.random.default_rng`` (never a global
seed), so a case is a pure function of (suite, seed, index): case ``i`` of a suite is the same
whether 10 or 100 runs are asked for. A draw that does not make a valid scenario (a slot or a goal
inside an obstacle, ...) raises :class:`~skyform.scenario.errors.ScenarioError` in validation and is
redrawn from the same generator, so the retry is deterministic too.

The suites (documented in the README, "Comparing the methods"):

``seed-10x5``
    The paper's table setting: 10 drones (a leader and 9 followers in a wedge or a 3 x 3 box
    behind it) and 5 obstacles, cylinders and cones (at least one of each), standing in the
    corridor between the formation's start and its goal 60-90 m away.
``seed-50``
    The paper's oscillation setting ("simulations with up to 50 drones"): a leader and 49
    followers on a 7 x 7 horizontal lattice, 8 obstacles in a corridor as wide as the formation,
    goal 80-120 m away.
``moving-10``
    Obstacles that move: a seed-10x5 formation with 3 standing obstacles and one to three
    cylinders crossing the straight path about when the formation passes (docs/method.md,
    "Moving obstacles"); the suite of ten is its first ten cases.

Nothing here is tuned per method: both methods plan the very same scenario with the same
``Params`` (the paper's table).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any, TypedDict

import numpy as np

from skyform.core.formation import slots_of
from skyform.geometry.obstacles import Cone, Cylinder, ObstacleArrays, clearance
from skyform.scenario.errors import ScenarioError
from skyform.scenario.load import scenario_from_data
from skyform.scenario.model import Scenario

MAX_DRAWS = 1000
"""A suite gives up (ScenarioError) after this many invalid draws for one case."""


def follower_specs(offsets: np.ndarray, digits: int | None = None) -> list[dict[str, float]]:
    """Slots ``{l, alpha_deg, beta_deg}`` (E8) of followers whose goals sit at ``offsets`` (k, 3)
    [m] from the formation leader; rounded to ``digits`` decimals if given (compact files)."""
    s = slots_of(np.zeros(3), np.asarray(offsets, dtype=np.float64).reshape(-1, 3))
    if digits is not None:
        s = np.round(s, digits)
    return [{"l": float(a), "alpha_deg": float(b), "beta_deg": float(c)} for a, b, c in s]


def _obstacle(rng: np.random.Generator, kind: str, x: float, y: float, z_fly: float) -> dict:
    """A cylinder or a cone at (x, y) tall enough to stand in the way at flight height z_fly."""
    if kind == "cylinder":
        radius = rng.uniform(1.5, 3.5)
        height = z_fly + rng.uniform(5.0, 25.0)
    else:
        radius = rng.uniform(3.0, 7.0)
        height = z_fly + rng.uniform(8.0, 30.0)
    return {
        "type": kind,
        "x": round(float(x), 3),
        "y": round(float(y), 3),
        "radius": round(float(radius), 3),
        "height": round(float(height), 3),
    }


def _kinds(rng: np.random.Generator, m: int) -> list[str]:
    """m obstacle types with at least one cylinder and one cone (m >= 2)."""
    n_cyl = int(rng.integers(1, m))
    kinds = ["cylinder"] * n_cyl + ["cone"] * (m - n_cyl)
    return [kinds[i] for i in rng.permutation(m)]


def _corridor_obstacles(
    rng: np.random.Generator, start, goal, m: int, half_width: float, z_fly: float
) -> list[dict]:
    """m obstacles between 20 % and 80 % of the way from start to goal, within ``half_width``
    metres either side of the straight line."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    axis = goal[:2] - start[:2]
    axis /= np.linalg.norm(axis)
    side = np.array([-axis[1], axis[0]])
    out = []
    for kind in _kinds(rng, m):
        t = rng.uniform(0.2, 0.8)
        lat = rng.uniform(-half_width, half_width)
        xy = start[:2] + t * (goal[:2] - start[:2]) + lat * side
        out.append(_obstacle(rng, kind, xy[0], xy[1], z_fly))
    return out


def _draw_10x5(rng: np.random.Generator, name: str) -> dict[str, Any]:
    z0 = rng.uniform(8.0, 14.0)
    goal = [rng.uniform(60.0, 90.0), rng.uniform(-10.0, 10.0), z0 + rng.uniform(-3.0, 3.0)]
    s = rng.uniform(3.5, 5.0)  # slot spacing [m]
    if rng.random() < 0.5:
        # wedge: four ranks on each side at half-angle phi, a ninth behind the first rank
        phi = math.radians(rng.uniform(30.0, 45.0))
        ranks = np.array([1, 1, 2, 2, 3, 3, 4, 4])
        sides = np.array([1, -1] * 4)
        off = np.stack(
            [-ranks * s * math.cos(phi), sides * ranks * s * math.sin(phi), 0 * ranks], axis=1
        )
        off = np.vstack([off, [-2 * s * math.cos(phi), 0.0, 0.0]])
        shape = "wedge"
    else:
        # box: a 3 x 3 grid in the plane s metres behind the formation leader
        j, k = np.meshgrid([-1, 0, 1], [-1, 0, 1], indexing="ij")
        off = np.stack([np.full(9, -s), s * j.ravel(), s * k.ravel()], axis=1)
        shape = "box"
    start = [0.0, 0.0, z0]
    return {
        "name": name,
        "description": f"seed-10x5 case: a leader and 9 followers in a {shape} "
        f"(spacing {s:.2f} m), 5 obstacles between start and goal",
        "leader": {"start": [round(v, 3) for v in start], "goal": [round(v, 3) for v in goal]},
        "followers": follower_specs(off, 9),
        "obstacles": _corridor_obstacles(rng, start, goal, 5, 6.0, z0),
        "stop": {"goal_tolerance": 0.1, "max_iterations": 4000},
    }


def _draw_50(rng: np.random.Generator, name: str) -> dict[str, Any]:
    z0 = rng.uniform(10.0, 15.0)
    goal = [rng.uniform(80.0, 120.0), rng.uniform(-15.0, 15.0), z0 + rng.uniform(-3.0, 3.0)]
    s = rng.uniform(3.5, 4.5)
    i, j = np.meshgrid(np.arange(7), np.arange(7) - 3, indexing="ij")
    off = np.stack([-(1 + i.ravel()) * s, j.ravel() * s, np.zeros(49)], axis=1)
    start = [0.0, 0.0, z0]
    return {
        "name": name,
        "description": f"seed-50 case: a leader and 49 followers on a 7 x 7 lattice "
        f"(spacing {s:.2f} m), 8 obstacles between start and goal",
        "leader": {"start": [round(v, 3) for v in start], "goal": [round(v, 3) for v in goal]},
        "followers": follower_specs(off, 9),
        "obstacles": _corridor_obstacles(rng, start, goal, 8, 3.5 * s, z0),
        "stop": {"goal_tolerance": 0.1, "max_iterations": 5000},
    }


def _draw_moving(rng: np.random.Generator, name: str) -> dict[str, Any]:
    """A seed-10x5 formation with 3 standing obstacles, and 1-3 cylinders (masts, cranes) that
    cross the straight line from start to goal, each where and about when the formation gets
    there on the nominal clock (:func:`skyform.apf.clock.nominal_clock`), at 1.5-4 m/s."""
    from skyform.apf.clock import pace, start_time
    from skyform.scenario.model import Limits

    base = _draw_10x5(rng, name)
    base["obstacles"] = base["obstacles"][:3]
    start = np.array(base["leader"]["start"], float)
    goal = np.array(base["leader"]["goal"], float)
    axis = (goal - start)[:2]
    length = float(np.linalg.norm(axis))
    axis /= length
    side = np.array([-axis[1], axis[0]])
    v_nom = pace(Limits())  # the nominal clock at the default limits
    # when the formation leaves its start: tau_0 without most of its slack (the crossings are
    # aimed at the formation's passage, whichever way the slack falls)
    t0 = start_time(Limits(), float(start[2]), slack=1.0)
    k = int(rng.integers(1, 4))
    for f in rng.uniform(0.25, 0.75, size=k):
        cross = start[:2] + f * length * axis
        speed = rng.uniform(1.5, 4.0)
        t_cross = t0 + f * length / v_nom + rng.uniform(-2.0, 2.0)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        a = cross - sign * 40.0 * side
        b = cross + sign * 40.0 * side
        ta = max(0.0, t_cross - 40.0 / speed)
        tb = ta + 80.0 / speed
        base["obstacles"].append(
            {
                "type": "cylinder",
                "radius": round(float(rng.uniform(1.0, 2.5)), 3),
                "height": round(float(start[2] + rng.uniform(8.0, 20.0)), 3),
                "motion": {
                    "path": [
                        [round(ta, 3), round(float(a[0]), 3), round(float(a[1]), 3)],
                        [round(tb, 3), round(float(b[0]), 3), round(float(b[1]), 3)],
                    ]
                },
            }
        )
    base["description"] = f"moving-10 case: {base['description'][len('seed-10x5 case: ') :]}"
    base["description"] += f" (3 standing), {k} crossing the path"
    return base


SUITES: dict[str, Callable[[np.random.Generator, str], dict[str, Any]]] = {
    "seed-10x5": _draw_10x5,
    "seed-50": _draw_50,
    "moving-10": _draw_moving,
}


def suite_names() -> list[str]:
    return sorted(SUITES)


def generate(suite: str, seed: int, index: int) -> Scenario:
    """Case ``index`` of ``suite`` for ``seed``: a valid Scenario, deterministic in its inputs.

    Raises
    ------
    ValueError
        For an unknown suite.
    ScenarioError
        If no valid case was drawn in ``MAX_DRAWS`` tries (not expected for the built-in suites).
    """
    try:
        draw = SUITES[suite]
    except KeyError:
        raise ValueError(f"unknown suite {suite!r} (known: {', '.join(suite_names())})") from None
    rng = np.random.default_rng([seed, index])
    name = f"{suite}-s{seed}-{index:03d}"
    last = None
    for _ in range(MAX_DRAWS):
        try:
            return scenario_from_data(draw(rng, name), f"<suite {suite}>")
        except ScenarioError as e:
            last = e
    raise ScenarioError(f"no valid case in {MAX_DRAWS} draws (last: {last})", source=suite)


def suite(name: str, runs: int, seed: int = 0) -> Iterator[Scenario]:
    """The first ``runs`` cases of suite ``name`` for ``seed``."""
    for i in range(runs):
        yield generate(name, seed, i)


# --- large formations (benchmarks, show-10k) ----------------------------------------------------


def lattice_offsets(n_followers: int, spacing: float) -> np.ndarray:
    """Slot offsets (n_followers, 3) [m] of a block formation behind a leader.

    The block is a lattice of pitch ``spacing`` about 1 : 4 : 2.5 (depth : width : height),
    the formation leader in the middle of its front face; the followers take the lattice points
    nearest
    the formation leader, so every pair of slots is at least ``spacing`` apart.
    """
    n = n_followers + 1
    nx = max(1, round((n / 10) ** (1 / 3)))
    ny = 4 * nx
    nz = max(1, math.ceil(n / (nx * ny)))
    while nx * ny * nz < n:
        ny += 1
    ix, iy, iz = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    pts = np.stack([-ix.ravel(), iy.ravel() - (ny - 1) // 2, iz.ravel() - (nz - 1) // 2], axis=1)
    pts = pts.astype(np.float64) * spacing
    d = np.linalg.norm(pts, axis=1)
    order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0], d))  # nearest first, ties fixed
    assert d[order[0]] == 0.0
    return pts[order[1:n]]


def large_formation(
    n: int,
    n_obstacles: int = 20,
    seed: int = 0,
    spacing: float = 3.2,
    name: str | None = None,
    max_iterations: int = 5000,
    digits: int | None = 6,
) -> dict[str, Any]:
    """A scenario (as a dict) of one leader and ``n - 1`` followers flying as a block past
    ``n_obstacles`` cylinders and cones.

    The block (see :func:`lattice_offsets`) starts with its lowest layer at 10 m or more. The
    obstacles stand in a field that begins 2 m ahead of the block's front and is as wide as the
    block, taller than the block (no drone passes over a top); the formation leader's goal lies 20
    m past
    the field's end plus the block's depth, so the whole block ends clear of the obstacles.
    Slots are rounded to ``digits`` decimals (a compact file); the spacing is validated like any
    scenario's.
    """
    rng = np.random.default_rng(seed)
    off = lattice_offsets(n - 1, spacing)
    lo = off.min(axis=0) if n > 1 else np.zeros(3)
    hi = off.max(axis=0) if n > 1 else np.zeros(3)
    z0 = float(10.0 - lo[2])
    depth = float(-lo[0])
    top = z0 + float(hi[2])
    field_len = max(30.0, 0.6 * float(hi[1] - lo[1]))
    goal_x = 2.0 + field_len + depth + 20.0
    obstacles = []
    starts = np.vstack([np.zeros((1, 3)), off]) + np.array([0.0, 0.0, z0])
    for kind in _kinds(rng, n_obstacles) if n_obstacles >= 2 else ["cylinder"] * n_obstacles:
        x = rng.uniform(2.0, 2.0 + field_len)
        y = rng.uniform(lo[1], hi[1])
        # taller than the block: no drone flies over a top, where the paper's distance is
        # blind (docs/method.md, E1-E2)
        if kind == "cylinder":
            r, h = rng.uniform(1.5, 4.0), top + rng.uniform(5.0, 25.0)
        else:
            r, h = rng.uniform(3.0, 8.0), top + rng.uniform(10.0, 40.0)
        # a start within the default limits.min_clearance of it is refused:
        # move it along the field (draws nothing more where no start is that close)
        for _ in range(50):
            cls = Cylinder if kind == "cylinder" else Cone
            obs = ObstacleArrays.of([cls(round(float(x), 3), round(float(y), 3), r, h)])
            if float(clearance(starts, obs).min()) >= 0.2 + 1e-3:
                break
            x = rng.uniform(2.0, 2.0 + field_len)
        obstacles.append(
            {
                "type": kind,
                "x": round(float(x), 3),
                "y": round(float(y), 3),
                "radius": round(float(r), 3),
                "height": round(float(h), 3),
            }
        )
    return {
        "name": name or f"formation-{n}",
        "description": f"A leader and {n - 1} followers in a block (spacing {spacing:g} m) fly "
        f"past {n_obstacles} cylinders and cones.",
        "leader": {
            "start": [0.0, 0.0, round(float(z0), 3)],
            "goal": [round(goal_x, 3), 0.0, round(float(z0), 3)],
        },
        "followers": follower_specs(off, digits),
        "obstacles": obstacles,
        "stop": {"goal_tolerance": 0.1, "max_iterations": max_iterations},
    }


class LargeFormationArgs(TypedDict):
    """Keyword arguments of :func:`large_formation` (as in :data:`SHOW_10K`)."""

    n: int
    n_obstacles: int
    seed: int
    spacing: float
    max_iterations: int


SHOW_10K: LargeFormationArgs = {
    "n": 10_000,
    "n_obstacles": 20,
    "seed": 0,
    "spacing": 3.2,
    "max_iterations": 4000,
}
"""The built-in ``show-10k``: (4000 + 1) frames x 10,000 drones x 24 bytes = 0.96 GB of
trajectory at most (a run that stops early touches only the frames it fills)."""


def show_10k_yaml() -> str:
    """The text of the built-in ``show-10k.yaml`` (``benchmarks/make_show_10k.py`` writes it)."""
    import yaml

    d = large_formation(**SHOW_10K, name="show-10k")
    d["description"] = (
        "10,000 drones as one formation: a leader and 9,999 followers in a block 3.2 m apart "
        "fly 126 m past 20 cylinders and cones taller than the block. Generated by "
        "skyform.analysis.suites.large_formation(10000, 20, seed=0)."
    )
    head = (
        "# show-10k: generated by benchmarks/make_show_10k.py "
        "(skyform.analysis.suites.show_10k_yaml);\n"
        "# one follower per line: slot distance l [m], angles alpha, beta [deg] "
        "behind their leader\n"
    )
    return head + yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=120)
