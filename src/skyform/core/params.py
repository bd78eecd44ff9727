"""Planner parameters: the paper's table as defaults, frozen and validated.

The paper's simulation table (Section "simulation") gives K_att = 1, K_obs = 10, K_rep = 10,
rho_obs = 3 m, rho_rep = 3 m, step d = 0.1 m and the tuning coefficient Re = 0.7; the
attractive exponent m = 2 is the paper's "typical" value.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticCustomError


class Method(StrEnum):
    """Which APF variant to plan with."""

    traditional = "traditional"
    improved = "improved"


def not_bool(v):
    """Refuse true/false where a number is expected: pydantic would read them as 1 and 0, and YAML
    reads ``yes``, ``no``, ``on``, ``off`` as booleans, so ``k_rep: off`` would silently be 0."""
    if isinstance(v, bool):
        raise PydanticCustomError("bool_not_number", "must be a number, not true/false")
    return v


FiniteFloat = Annotated[float, BeforeValidator(not_bool), Field(allow_inf_nan=False)]


class Params(BaseModel):
    """Gains, thresholds and switches of the planner.

    Every quantity has its unit beside it. Unknown keys are rejected (``extra="forbid"``) so a typo
    in a scenario file is an error rather than a silently ignored setting.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    # Lower bounds (ours, docs/method.md "Robustness"): with K_att below 1e-6 the attraction
    # K_att * (X - X_g) underflows (to 0 at K_att = 5e-324) and a free drone no longer moves;
    # with rho below RHO_FLOOR = 1e-6 m the clamped distance makes 1/rho - 1/rho_obs negative and
    # the repulsion attracts. 1 mm is far below any drone's size.
    k_att: FiniteFloat = Field(1.0, ge=1e-6, le=1e6, description="attraction gain K_att")
    k_obs: FiniteFloat = Field(10.0, ge=0, le=1e6, description="obstacle repulsion gain K_obs")
    k_rep: FiniteFloat = Field(10.0, ge=0, le=1e6, description="inter-drone repulsion gain K_rep")
    rho_obs: FiniteFloat = Field(
        3.0, ge=1e-3, le=1e3, description="obstacle influence distance rho_obs [m]"
    )
    rho_rep: FiniteFloat = Field(
        3.0, ge=1e-3, le=1e3, description="inter-drone influence distance rho_rep [m]"
    )
    step: FiniteFloat = Field(0.1, gt=0, le=10, description="distance moved per iteration d [m]")
    re: FiniteFloat = Field(
        0.7, gt=0, lt=1, description="tuning coefficient Re in (0, 1) of the improved repulsion"
    )
    m: FiniteFloat = Field(2.0, ge=1, le=4, description="attractive potential exponent m")
    # --- local minima (ours where the paper is silent; see docs/method.md) ---
    u_min: FiniteFloat = Field(
        1e-3,
        gt=0,
        le=1e3,
        description="stuck threshold U_min on |U_all(t+1) - U_all(t)| [potential units]",
    )
    escape: bool = Field(True, description="apply the Type 1 escape force (improved method only)")
    weighted: bool = Field(
        True, description="apply the Type 2 weighted repulsion (improved method only)"
    )
    goal_scaled: bool = Field(
        True, description="use the goal-distance-scaled obstacle repulsion (improved method only)"
    )
    subgoal: bool = Field(
        True,
        description="ours, improved method with escape on: a drone stuck twice in the same place "
        "follows sub-goals from a coarse global path (skyform.apf.subgoal)",
    )
    guard: bool = Field(
        True,
        description="ours, both methods: a step that would end inside a solid obstacle (true 3D) "
        "is not taken, and none goes below the ground (z = 0)",
    )
    paper_only: bool = Field(
        False,
        description="the paper's loop exactly: every addition of ours off (guard, safety layer, "
        "keep-right, Type 2 -> tangent escalation, keep-clear, follower catch-up, sub-goals)",
    )
    catch_up: FiniteFloat = Field(
        1.5,
        ge=1.0,
        le=4.0,
        description="ours, both methods: a follower behind its slot may step up to this multiple "
        "of d, its extra length changing smoothly by catch_up_rate (1: off; off under "
        "paper_only)",
    )
    catch_up_rate: FiniteFloat = Field(
        0.003,
        gt=0.0,
        le=1.0,
        description="ours: the most a follower's catch-up extra changes per iteration, as a "
        "fraction of d (its braking law too: docs/method.md, 'Follower catch-up')",
    )
    safety: bool = Field(
        True,
        description="ours, both methods: the safety layer keeps every pair >= limits.min_distance "
        "and every drone >= limits.min_clearance from solids, in continuous time",
    )
