"""`build_problem`: the refinement QP of one sample as OSQP matrices with a fixed sparsity.

The QP (REFINE.md "Formulation", research §1): minimise 0.5 z'Pz + q'z s.t. l <= Az <= u, with
z the piecewise-jerk states of both axes at K knots plus slacks (`refine/layout.py`). Row
families, in `RowLayout` order: initial state (equalities), integration (equalities),
kinematic rows (`refine/kinematic_rows.py`), trust region, collision half-planes
(`refine/collision_rows.py`), road-boundary half-planes (`refine/boundary_rows.py`), slack
sign rows. The pattern of P and A depends only on the config (`layout_for`), never on the
sample: inactive rows keep their entries and get l = -inf, u = +inf.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ppad_opt.kinematics import DenseTrajectory, unit_tangents
from refine.agents import AgentKnots, agent_knots, select_slots
from refine.boundary_rows import fill_boundary_rows
from refine.collision_rows import fill_collision_rows
from refine.config import RefineConfig
from refine.cost import build_cost
from refine.exceptions import RefineInputError
from refine.inputs import RefineInput
from refine.kinematic_rows import constant_kinematic_entries, fill_kinematic_rows
from refine.layout import ProblemLayout, layout_for
from refine.reference import (
    held_heading,
    initial_accel,
    reachable_heading,
    tracking_reference,
)
from refine.smoothing import smooth_states

__all__ = [
    "Linearisation",
    "PreparedSample",
    "RefineProblem",
    "build_problem",
    "first_linearisation",
    "prepare_sample",
    "relinearise",
    "stopping_tail",
]


_TURNING_RAD = 1e-3  # [rad] a turn into a knot larger than this: an escape still turns there


@dataclass(frozen=True)
class Linearisation:
    """Where the rows are linearised (planning frame).

    xy: (K, 2) [m] positions; velocity: (K, 2) [m/s]; trust_region: whether the trust-region
    rows |p_k - xy_k| <= cfg.trust_region_m are active (passes after the first); lat_scale /
    lon_scale: optional (K,) factors in (0, 1] on the lateral / longitudinal acceleration
    bounds per knot, tightened where an earlier answer failed the re-check
    (`kinematic_rows.tightened_scales`); heading_cone: the heading-cone rows (off for a retry
    of a pass the cone made infeasible); priority: optional (A, M)
    bool, the (agent, mode) pairs the previous answer overlaps: they get collision slots
    first; own_speed: the lateral rows are bounded at the linearisation's own speed even with
    the trust region on (an escape, whose speeds already meet the limits: `unavoidable`);
    keep_clear: the linearisation overlaps no agent box (a clear escape, or an answer of a
    pass from one), so its collision rows take each knot's best of eight faces (the agent's
    and the ego's: the separating axes of the check) and never ask for more clearance than
    the linearisation has (it meets them); hard_clear: moreover the collision rows are hard
    (no slack) with cfg.clear_margin_m (around a QP answer, which meets the dynamics rows; an
    escape integrated in speed and heading misses them by a few cm/s).
    """

    xy: np.ndarray
    velocity: np.ndarray
    trust_region: bool = False
    lat_scale: np.ndarray | None = None
    lon_scale: np.ndarray | None = None
    heading_cone: bool = True
    priority: np.ndarray | None = None
    own_speed: bool = False
    keep_clear: bool = False
    hard_clear: bool = False


@dataclass(frozen=True)
class RefineProblem:
    """One QP, ready for OSQP (or any QP solver through `P`, `q`, `A`, `l`, `u`).

    P: (n, n) CSC, upper triangle (OSQP convention); q: (n,); A: (m, n) CSC; l, u: (m,) with
    +-inf for absent bounds. P_data / A_data are the CSC data in the fixed pattern of `layout`
    (what `osqp.OSQP.update(Px=..., Ax=...)` takes). cost_constant: the constant term, so
    0.5 z'Pz + q'z + cost_constant is the full cost (>= 0).
    reference: the learned plan densified to the K knots (the tracking target).
    linearisation: where the rows were built; heading: (K,) [rad] the linearisation heading.
    collision_active: (S, K) bool rows in use; slot_agent / slot_mode: (S,) int the
    (agent, mode) of each collision slot, -1 when empty. boundary_active: (2, K) bool.
    """

    P_data: np.ndarray
    q: np.ndarray
    A_data: np.ndarray
    l: np.ndarray  # noqa: E741 (OSQP's name)
    u: np.ndarray
    cost_constant: float
    layout: ProblemLayout
    reference: DenseTrajectory
    linearisation: Linearisation
    heading: np.ndarray
    collision_active: np.ndarray
    slot_agent: np.ndarray
    slot_mode: np.ndarray
    boundary_active: np.ndarray

    @property
    def P(self) -> sp.csc_matrix:
        """(n, n) upper-triangular CSC cost matrix in the fixed pattern."""
        return self.layout.P_matrix(self.P_data)

    @property
    def A(self) -> sp.csc_matrix:
        """(m, n) CSC constraint matrix in the fixed pattern."""
        return self.layout.A_matrix(self.A_data)

    def row_violation(self, z: np.ndarray) -> np.ndarray:
        """(m,) max(l - Az, Az - u, 0) of a candidate solution z (n,), in row units."""
        az = self.layout.matvec_A(self.A_data, z)
        return np.maximum(np.maximum(self.l - az, az - self.u), 0.0)

    def max_hard_row_violation(self, z: np.ndarray) -> float:
        """Largest violation of the hard rows (all rows but collision/boundary) by z (n,)."""
        v = self.row_violation(z)[self.layout.hard_rows]
        return float(v.max(initial=0.0)) if np.isfinite(v).all() else float("inf")

    def objective(self, z: np.ndarray) -> float:
        """0.5 z'Pz + q'z (without `cost_constant`) of z (n,)."""
        return 0.5 * self.layout.quad_P(self.P_data, z) + float(self.q @ z)


@dataclass(frozen=True)
class PreparedSample:
    """The linearisation-independent part of one sample's QP (built once, reused by SCP).

    reference: the densified learned plan; agents: forecasts at the knots; init: (6,) the
    pinned knot-0 values of the ``initial`` rows; min_speed / max_speed: (K,) [m/s] the
    least / most speed the car can have at each knot (v_0 -+ max_decel / max_accel t);
    smooth: (2, 3K) the plan smoothed as the QP would without its inequality rows
    (`refine/smoothing.py`: p, v, a per axis; the first pass's linearisation heading and
    speed, and its primal warm start); P_data, q,
    cost_constant: the cost (it depends on the reference only). start_heading: [rad] the
    direction of v_0 (+y when it is 0). Collision slots are chosen
    per pass (`relinearise`).
    """

    inp: RefineInput
    cfg: RefineConfig
    layout: ProblemLayout
    reference: DenseTrajectory
    agents: AgentKnots
    init: np.ndarray
    min_speed: np.ndarray
    max_speed: np.ndarray
    smooth: np.ndarray
    start_heading: float
    P_data: np.ndarray
    q: np.ndarray
    cost_constant: float


def prepare_sample(inp: RefineInput, cfg: RefineConfig) -> PreparedSample:
    """The reference, agents, pinned state and cost of `inp` (`build_problem` for the errors)."""
    if not inp.is_finite():
        raise RefineInputError(
            f"RefineInput {inp.sample_token!r}: plan_xy / ego state must be finite to build a QP"
        )
    ref = tracking_reference(inp, cfg)
    layout = layout_for(cfg.num_knots, cfg.collision_slots, cfg.boundary_rows_per_side)
    agents = agent_knots(inp, cfg)
    a0 = initial_accel(inp, cfg)
    v0 = inp.ego_velocity_mps
    init = np.array([0.0, v0[0], a0[0], 0.0, v0[1], a0[1]])  # `initial` row order
    t = cfg.knot_dt_s * np.arange(cfg.num_knots)
    decel = (1.0 - cfg.row_margin) * cfg.limits.max_decel_mps2
    speed0 = float(np.hypot(v0[0], v0[1]))
    min_speed = np.maximum(speed0 - decel * t, 0.0)
    max_speed = speed0 + (1.0 - cfg.row_margin) * cfg.limits.max_accel_mps2 * t
    smooth = smooth_states(ref.xy, ref.accel, init, cfg)
    p_data, q, const = build_cost(layout, ref.xy, ref.heading, cfg, ref.accel)
    start = float(np.arctan2(v0[1], v0[0])) if np.hypot(v0[0], v0[1]) > 1e-9 else np.pi / 2
    return PreparedSample(
        inp,
        cfg,
        layout,
        ref,
        agents,
        init,
        min_speed,
        max_speed,
        smooth,
        start,
        p_data,
        q,
        const,
    )


@functools.lru_cache(maxsize=8)
def _constant_rows(layout: ProblemLayout, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A data (COO order), l and u with every sample-independent entry filled (read-only)."""
    nnz = int(layout.A_indices.shape[0])
    coo, l, u = np.zeros(nnz), np.zeros(layout.m), np.zeros(layout.m)  # noqa: E741
    layout.A_block(coo, "initial")[:] = 1.0
    pos = layout.A_block(coo, "dyn_pos")  # p_{k+1}, p_k, v_k, a_k, a_{k+1}
    pos[:] = [1.0, -1.0, -dt, -(dt**2) / 3.0, -(dt**2) / 6.0]
    vel = layout.A_block(coo, "dyn_vel")  # v_{k+1}, v_k, a_k, a_{k+1}
    vel[:] = [1.0, -1.0, -dt / 2.0, -dt / 2.0]
    constant_kinematic_entries(coo, layout, dt)
    layout.A_block(coo, "trust")[:] = 1.0
    layout.A_block(coo, "slack")[:] = 1.0
    rows = layout.rows
    l[rows["trust"]], u[rows["trust"]] = -np.inf, np.inf
    l[rows["slack"]], u[rows["slack"]] = 0.0, np.inf
    for arr in (coo, l, u):
        arr.setflags(write=False)
    return coo, l, u


def stopping_tail(
    heading: np.ndarray,
    speed_lin: np.ndarray,
    cfg: RefineConfig,
    start_heading: float,
    turning: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Linearisation heading (K,) [rad] and heading-cone half angles (K,) [rad] for SCP passes.

    The final stretch of knots where the linearisation is slower than
    cfg.stop_freeze_speed_mps (the car is stopping) and, given `turning` (K,) bool, does not
    turn into the knot, keeps the heading of the knot before it, with a cone of 0: the
    velocity may not turn there. At low speed any lateral acceleration
    is a large curvature (kappa = a_lat / v^2), which the linearised lateral rows cannot see
    when the answer brakes harder than its linearisation; a stopping car moves straight.
    Elsewhere the cone is cfg.max_heading_deviation_rad. Knot 0 never belongs to the tail;
    a tail from knot 1 on (no fast knot) keeps `start_heading` [rad], the direction of the
    pinned v_0 itself (any other would force a sideways jump within one knot).
    """
    k = heading.shape[0]
    cone = np.full(k, cfg.max_heading_deviation_rad)
    slow = speed_lin < cfg.stop_freeze_speed_mps
    if turning is not None:
        slow &= ~turning
    fast = np.nonzero(~slow)[0]
    first = max(int(fast[-1]) + 1 if fast.size else 1, 1)  # first knot of the slow tail
    if first >= k:
        return heading, cone
    heading = heading.copy()
    heading[first:] = heading[first - 1] if first > 1 else start_heading
    cone[first:] = 0.0
    return heading, cone


def first_linearisation(prep: PreparedSample) -> Linearisation:
    """The first pass's: the learned plan's positions with the smoothed plan's velocities
    (`refine/smoothing.py`), no trust region, the heading cone on (a car cannot slide
    sideways: without it a slow answer may move across its rows' heading)."""
    k = prep.layout.num_knots
    return Linearisation(prep.reference.xy, prep.smooth[:, k : 2 * k].T, trust_region=False)


def relinearise(prep: PreparedSample, linearisation: Linearisation | None = None) -> RefineProblem:
    """The QP of a prepared sample, rows linearised at `linearisation` (None: the first
    pass's, `first_linearisation`).

    Headings are clamped to what the car can reach (`reference.reachable_heading`); the
    lateral rows are bounded at the linearisation speed (passes >= 2: cfg.scp_speed_factor
    times the smaller of the previous answer's and the plan's), never below the least speed
    the car can have; the collision slots are chosen along the linearisation, the pairs the
    previous answer overlaps first.
    """
    cfg, layout, ref, inp = prep.cfg, prep.layout, prep.reference, prep.inp
    if linearisation is None:
        linearisation = first_linearisation(prep)
    speed_lin = np.hypot(linearisation.velocity[:, 0], linearisation.velocity[:, 1])
    raw = held_heading(linearisation.velocity, ref.heading)
    raw[0] = prep.start_heading  # the pinned v_0's own direction anchors the rate limit
    margin = cfg.row_margin if linearisation.trust_region else cfg.first_pass_row_margin
    heading = reachable_heading(raw, np.maximum(speed_lin, prep.min_speed), cfg, margin)
    speed = speed_lin
    if linearisation.trust_region and not linearisation.own_speed:  # an SCP pass: the next
        # answer may brake further, so its lateral rows are bounded at a lower speed
        speed = cfg.scp_speed_factor * np.minimum(speed_lin, ref.speed)
    turning = None  # an escape's turns meet the limits at its speeds: its tail starts after
    if linearisation.own_speed:  # its last turn (a creeping turn has none)
        turn = np.diff(raw, prepend=raw[0])
        turning = np.abs((turn + np.pi) % (2 * np.pi) - np.pi) > _TURNING_RAD
    heading, cone_k = stopping_tail(heading, speed_lin, cfg, prep.start_heading, turning)
    cone = cone_k if linearisation.heading_cone else None
    speed = np.clip(speed, prep.min_speed, prep.max_speed)
    coo0, l0, u0 = _constant_rows(layout, cfg.knot_dt_s)
    coo, l, u = coo0.copy(), l0.copy(), u0.copy()  # noqa: E741
    l[layout.rows["initial"]] = u[layout.rows["initial"]] = prep.init
    scales = {"lat_scale": linearisation.lat_scale, "lon_scale": linearisation.lon_scale}
    tangent = unit_tangents(heading)  # the heading's trigonometry, once per pass
    fill_kinematic_rows(coo, l, u, layout, heading, speed, cfg, cone, margin=margin,
                        tangent=tangent, **scales)  # fmt: skip
    if linearisation.trust_region:
        tr = layout.rows["trust"]
        centre = np.concatenate([linearisation.xy[1:, 0], linearisation.xy[1:, 1]])
        l[tr], u[tr] = centre - cfg.trust_region_m, centre + cfg.trust_region_m
    slot_agent, slot_mode = select_slots(
        prep.agents, linearisation.xy + cfg.ego_center_ahead_m * tangent, cfg,
        linearisation.priority,
    )  # fmt: skip
    coll = fill_collision_rows(
        coo,
        l,
        u,
        layout,
        prep.agents,
        slot_agent,
        slot_mode,
        linearisation.xy,
        heading,
        cfg,
        tangent,
        linearisation.keep_clear,
        cfg.clear_margin_m if linearisation.hard_clear else None,
    )
    if linearisation.hard_clear:  # the collision rows are hard: s_coll <= 0
        u[layout.rows["slack"].start : layout.rows["slack"].start + layout.s_coll.size] = 0.0
    bnd = fill_boundary_rows(
        coo, l, u, layout, inp.boundary_segments, linearisation.xy, heading, cfg, tangent
    )
    return RefineProblem(
        P_data=prep.P_data,
        q=prep.q,
        A_data=coo[layout.A_perm],
        l=l,
        u=u,
        cost_constant=prep.cost_constant,
        layout=layout,
        reference=ref,
        linearisation=linearisation,
        heading=heading,
        collision_active=coll,
        slot_agent=slot_agent,
        slot_mode=slot_mode,
        boundary_active=bnd,
    )


def build_problem(
    inp: RefineInput, cfg: RefineConfig, linearisation: Linearisation | None = None
) -> RefineProblem:
    """The QP of `inp` linearised at `linearisation` (None: the densified learned plan).

    Pure: the same input gives the same matrices; the sparsity pattern depends on cfg only.
    Raises RefineInputError when the plan or ego state is not finite or the plan does not
    have cfg.num_waypoints waypoints.
    """
    return relinearise(prepare_sample(inp, cfg), linearisation)
