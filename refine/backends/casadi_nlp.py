"""The nonlinear reference backend (`backend: nlp`): a kinematic bicycle solved by ipopt.

Model (curvature form of the kinematic bicycle, kappa = tan(delta) / L, so the curvature rate
is the steering rate scaled by the wheelbase): states at the K knots (dt = knot_dt_s, 31 knots
over 3 s) x, y [m] (the planned LiDAR point), yaw psi [rad], speed v [m/s], curvature kappa
[1/m] and longitudinal acceleration a [m/s^2]; control per interval the curvature rate
sigma [1/(m s)]. Trapezoidal integration, the same order as the QP's piecewise-jerk rows:
v+ = v + dt (a + a+) / 2, kappa+ = kappa + dt sigma, psi+ = psi + dt (v kappa + v+ kappa+) / 2,
(x, y)+ = (x, y) + dt (v t(psi) + v+ t(psi+)) / 2. Knot 0 is the current ego state.

Cost: the QP's (`refine/cost.py`) on the Cartesian quantities of the model: tracking
w_lon (t_ref . e)^2 + w_lat (n_ref . e)^2 at knots 1..K-1, acceleration w_accel |a_vec|^2 with
a_vec = a t(psi) + v^2 kappa n(psi), jerk w_jerk |(a_vec+ - a_vec) / dt|^2, slacks
w_slack s^2 + w_slack_linear s. Knot 0 holds the QP's pinned state (its acceleration clipped
to what the car can do, `reference.initial_accel`, read from the problem's ``initial`` rows).
Hard rows, exact instead of linearised, each limit times (1 - row_margin) like the QP's:
0 <= v <= v_max, -decel <= a <= accel, |v^2 kappa| <= a_lat, |kappa| <= kappa_max,
|v kappa| <= yaw_rate_max, |j_vec| <= j_max on every interval.
Soft rows: the collision and boundary half-planes of the `RefineProblem` (same separating
axes, bounds and activation), with the footprint projection r(h) = hl |h . t(psi_k)| +
hw |h . n(psi_k)| and the centre offset evaluated at the model's own heading (|x| smoothed
as sqrt(x^2 + 1e-6)); one slack per slot / boundary side and knot, like the QP's.

About 20-100x slower than the QP (bench); it measures what the linearisation costs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from refine.backends.ipopt_reference import IpoptQpReference
from refine.config import RefineConfig
from refine.layout import SOFT_ROW_SCALE
from refine.problem import RefineProblem
from refine.reference import held_heading

__all__ = ["IpoptQpReference", "NlpSolution", "NlpSolver", "row_half_planes"]

_ABS_EPS2 = 1e-6  # smoothing of |x| (m^2 units of the projections)


@dataclass(frozen=True)
class NlpSolution:
    """One bicycle-model solve. xy: (K, 2) [m]; yaw: (K,) [rad]; speed: (K,) [m/s];
    curvature: (K,) [1/m]; lon_accel: (K,) [m/s^2]; velocity / accel: (K, 2) Cartesian
    [m/s], [m/s^2]; slack: (S + 2, K-1) [m] collision-slot and boundary-side slacks per
    knot; found: ipopt "Solve_Succeeded"; objective: the cost (without the constant tracking
    term, like `RefineProblem.objective`); solve_time_s: [s] the ipopt call."""

    xy: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    curvature: np.ndarray
    lon_accel: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    slack: np.ndarray
    found: bool
    status: str
    objective: float
    iterations: int
    solve_time_s: float


def row_half_planes(
    problem: RefineProblem, family: str, cfg: RefineConfig
) -> tuple[np.ndarray, ...]:
    """The soft rows of `family` ("collision" or "boundary") as heading-free half-planes.

    Returns h (R, K-1, 2) unit normals, base (R, K-1) [m] and active (R, K-1) bool, R = S
    slots or 2 R boundary rows (side, row), such that h . p_k + ahead (h . t_k) - r_k(h) + s >= base
    (`refine/collision_rows.py`, `refine/boundary_rows.py`): base = l + ahead (h . t_lin) -
    r_lin(h) with the linearisation heading of the problem."""
    lay = problem.layout
    k = lay.num_knots
    rows = lay.rows[family]
    a = problem.A.tocsr()[rows]
    r = (rows.stop - rows.start) // (k - 1)
    ks = np.tile(np.arange(1, k), r)
    hx = np.asarray(a[np.arange(a.shape[0]), lay.p[0, ks]]).reshape(r, k - 1)
    hy = np.asarray(a[np.arange(a.shape[0]), lay.p[1, ks]]).reshape(r, k - 1)
    h = np.stack([hx, hy], axis=-1) / SOFT_ROW_SCALE  # the rows are in SOFT_ROW_SCALE units
    low = problem.l[rows].reshape(r, k - 1) / SOFT_ROW_SCALE
    active = np.isfinite(low)
    t = np.stack([np.cos(problem.heading[1:]), np.sin(problem.heading[1:])], axis=-1)
    n = np.stack([-t[:, 1], t[:, 0]], axis=-1)
    ht, hn = (h * t).sum(-1), (h * n).sum(-1)
    r_lin = 0.5 * cfg.ego_length_m * np.abs(ht) + 0.5 * cfg.ego_width_m * np.abs(hn)
    base = np.where(active, low + cfg.ego_center_ahead_m * ht - r_lin, 0.0)
    return h, base, active


class NlpSolver:
    """ipopt on the bicycle model (module docstring), built once per (K, S) and reused.

    tol / max_iter: ipopt's; options: further ipopt options (without "ipopt.").
    """

    def __init__(
        self,
        cfg: RefineConfig,
        tol: float = 1e-6,
        max_iter: int = 300,
        options: dict[str, Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.tol = tol
        self.max_iter = max_iter
        self.options = dict(options or {})
        self._built: dict[tuple[int, int], tuple[ca.Function, np.ndarray, np.ndarray, int]] = {}

    # ---------------------------------------------------------------- model
    def _build(self, s: int, rb: int) -> tuple[ca.Function, np.ndarray, np.ndarray, int]:
        cfg, lim = self.cfg, self.cfg.limits
        k, dt = cfg.num_knots, cfg.knot_dt_s
        hl, hw, ahead = 0.5 * cfg.ego_length_m, 0.5 * cfg.ego_width_m, cfg.ego_center_ahead_m
        X, Y, PSI, V, KAP, ACC = (ca.SX.sym(nm, k) for nm in ("x", "y", "psi", "v", "kappa", "a"))
        SIG = ca.SX.sym("sigma", k - 1)
        SL = ca.SX.sym("slack", s + 2, k - 1)
        w = ca.vertcat(X, Y, PSI, V, KAP, ACC, SIG, ca.vec(SL))
        groups = s + 2 * rb  # row groups: the slots, then (side, row) of the boundary
        ref = ca.SX.sym("ref", k, 3)  # x, y, heading of the tracking reference
        init = ca.SX.sym("init", 5)  # psi0, v0, kappa0, a0 (lon), unused
        hp = ca.SX.sym("h", groups, 2 * (k - 1))  # half-plane normals (x block, y block)
        base = ca.SX.sym("base", groups, k - 1)
        act = ca.SX.sym("act", groups, k - 1)
        par = ca.vertcat(ca.vec(ref), init, ca.vec(hp), ca.vec(base), ca.vec(act))
        c, sn = ca.cos(PSI), ca.sin(PSI)
        ax_vec = ACC * c - V**2 * KAP * sn  # Cartesian acceleration (K,)
        ay_vec = ACC * sn + V**2 * KAP * c
        g, lbg, ubg = [], [], []

        def add(expr: ca.SX, lo: float | np.ndarray, hi: float | np.ndarray) -> None:
            g.append(expr)
            size = expr.shape[0]
            lbg.append(np.broadcast_to(lo, (size,)))
            ubg.append(np.broadcast_to(hi, (size,)))

        # initial state and dynamics
        add(
            ca.vertcat(
                X[0], Y[0], PSI[0] - init[0], V[0] - init[1], KAP[0] - init[2], ACC[0] - init[3]
            ),
            0.0,
            0.0,
        )
        i0, i1 = slice(0, k - 1), slice(1, k)
        add(V[i1] - V[i0] - dt * (ACC[i0] + ACC[i1]) / 2, 0.0, 0.0)
        add(KAP[i1] - KAP[i0] - dt * SIG, 0.0, 0.0)
        add(PSI[i1] - PSI[i0] - dt * (V[i0] * KAP[i0] + V[i1] * KAP[i1]) / 2, 0.0, 0.0)
        add(X[i1] - X[i0] - dt * (V[i0] * c[i0] + V[i1] * c[i1]) / 2, 0.0, 0.0)
        add(Y[i1] - Y[i0] - dt * (V[i0] * sn[i0] + V[i1] * sn[i1]) / 2, 0.0, 0.0)
        # kinematic limits (knots 1..K-1)
        sc = 1.0 - cfg.row_margin  # the QP's tightened limits: both answer the same question
        add(V[i1], 0.0, sc * lim.max_speed_mps)
        add(ACC[i1], -sc * lim.max_decel_mps2, sc * lim.max_accel_mps2)
        add(V[i1] ** 2 * KAP[i1], -sc * lim.max_lat_accel_mps2, sc * lim.max_lat_accel_mps2)
        add(KAP[i1], -sc * lim.max_curvature_per_m, sc * lim.max_curvature_per_m)
        add(V[i1] * KAP[i1], -sc * lim.max_yaw_rate_rps, sc * lim.max_yaw_rate_rps)
        jx = (ax_vec[i1] - ax_vec[i0]) / dt
        jy = (ay_vec[i1] - ay_vec[i0]) / dt
        add(jx**2 + jy**2, 0.0, (sc * lim.max_jerk_mps3) ** 2)
        # soft half-planes at the model heading
        t_x, t_y = c[i1].T, sn[i1].T  # (1, K-1)
        for r in range(groups):
            slack = SL[r if r < s else s + (r - s) // rb, :]  # a knot's boundary rows share it
            hx, hy = hp[r, : k - 1], hp[r, k - 1 :]
            ht = hx * t_x + hy * t_y
            hn = -hx * t_y + hy * t_x
            proj = hl * ca.sqrt(ht**2 + _ABS_EPS2) + hw * ca.sqrt(hn**2 + _ABS_EPS2)
            row = hx * X[i1].T + hy * Y[i1].T + ahead * ht - proj - base[r, :]
            add((act[r, :] * row + slack).T, 0.0, np.inf)
        # cost
        tr = ca.cos(ref[1:, 2]), ca.sin(ref[1:, 2])
        ex, ey = X[i1] - ref[1:, 0], Y[i1] - ref[1:, 1]
        e_lon = ex * tr[0] + ey * tr[1]
        e_lat = -ex * tr[1] + ey * tr[0]
        cost = cfg.w_track_lon * ca.sumsqr(e_lon) + cfg.w_track_lat * ca.sumsqr(e_lat)
        cost += cfg.w_accel * (ca.sumsqr(ax_vec[i1]) + ca.sumsqr(ay_vec[i1]))
        cost += cfg.w_jerk * (ca.sumsqr(jx) + ca.sumsqr(jy))
        cost += cfg.w_slack * ca.sumsqr(SL) + cfg.w_slack_linear * ca.sum1(ca.vec(SL))
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": self.tol,
            "ipopt.max_iter": self.max_iter,
        }
        opts.update({f"ipopt.{key}": v for key, v in self.options.items()})
        solver = ca.nlpsol(
            "refine_bicycle_ipopt",
            "ipopt",
            {"x": w, "p": par, "f": cost, "g": ca.vertcat(*g)},
            opts,
        )
        return solver, np.concatenate(lbg), np.concatenate(ubg), int(w.shape[0])

    # ---------------------------------------------------------------- solve
    def solve(
        self,
        problem: RefineProblem,
        ego_accel_mps2: np.ndarray | None,
        warm_xy: np.ndarray | None = None,
        warm_velocity: np.ndarray | None = None,
    ) -> NlpSolution:
        """Solve the bicycle NLP for the reference, rows and ego state of `problem`.

        ego_accel_mps2: (2,) [m/s^2] current acceleration (None = 0); warm_xy / warm_velocity:
        (K, 2) optional initial guess (e.g. the QP answer; default: the tracking reference).
        """
        cfg, lim = self.cfg, self.cfg.limits
        s, rb = problem.layout.num_slots, problem.layout.boundary_rows
        if (s, rb) not in self._built:
            self._built[(s, rb)] = self._build(s, rb)
        solver, lbg, ubg, nw = self._built[(s, rb)]
        ref = problem.reference
        v0 = ref.velocity[0]
        psi0 = float(held_heading(v0[None], ref.heading[:1])[0])
        speed0 = float(np.hypot(*v0))
        t0v, n0v = np.array([np.cos(psi0), np.sin(psi0)]), np.array([-np.sin(psi0), np.cos(psi0)])
        del ego_accel_mps2  # the QP's pinned (clipped) a_0 is used, so both start alike
        acc0 = problem.l[problem.layout.rows["initial"]][[2, 5]]
        a0 = float(acc0 @ t0v)
        kap0 = float(acc0 @ n0v) / speed0**2 if speed0 >= 0.5 else 0.0
        kap0 = float(np.clip(kap0, -lim.max_curvature_per_m, lim.max_curvature_per_m))
        h_c, b_c, a_c = row_half_planes(problem, "collision", cfg)
        h_b, b_b, a_b = row_half_planes(problem, "boundary", cfg)
        h = np.concatenate([h_c, h_b])  # (S + 2 R, K-1, 2)
        hmat = np.concatenate([h[..., 0], h[..., 1]], axis=1)
        par = np.concatenate([
            np.column_stack([ref.xy, ref.heading]).reshape(-1, order="F"),
            [psi0, speed0, kap0, a0, 0.0],
            hmat.reshape(-1, order="F"),
            np.concatenate([b_c, b_b]).reshape(-1, order="F"),
            np.concatenate([a_c, a_b]).astype(float).reshape(-1, order="F"),
        ])  # fmt: skip
        w0 = self._guess(problem, warm_xy, warm_velocity, (psi0, speed0, kap0, a0), nw)
        t_start = time.perf_counter()
        try:
            out = solver(x0=w0, p=par, lbg=lbg, ubg=ubg, lbx=self._lbx(nw, s))
            w = np.asarray(out["x"], dtype=np.float64).reshape(-1)
            obj = float(out["f"]) - problem.cost_constant
        except RuntimeError:
            w, obj = np.full(nw, np.nan), float("nan")
        dt = time.perf_counter() - t_start
        stats = solver.stats()
        return self._unpack(w, obj, stats, dt, s)

    def _lbx(self, nw: int, s: int) -> np.ndarray:
        k = self.cfg.num_knots
        lbx = np.full(nw, -np.inf)
        lbx[7 * k - 1 : 7 * k - 1 + (s + 2) * (k - 1)] = 0.0
        return lbx

    def _guess(
        self,
        problem: RefineProblem,
        xy: np.ndarray | None,
        vel: np.ndarray | None,
        init: tuple[float, float, float, float],
        nw: int,
    ) -> np.ndarray:
        """Initial guess from a trajectory (K, 2) and its velocity (or the reference)."""
        ref = problem.reference
        p = ref.xy if xy is None or not np.isfinite(xy).all() else np.asarray(xy, float)
        v = ref.velocity if vel is None or not np.isfinite(vel).all() else np.asarray(vel, float)
        k, dt = self.cfg.num_knots, self.cfg.knot_dt_s
        speed = np.hypot(v[:, 0], v[:, 1])
        psi = np.unwrap(held_heading(v, ref.heading))
        kap = np.gradient(psi, dt) / np.maximum(speed, 0.5)
        acc = np.gradient(speed, dt)
        psi[0], speed[0], kap[0], acc[0] = init
        sig = np.diff(kap) / dt
        w0 = np.zeros(nw)
        w0[: 6 * k] = np.concatenate([p[:, 0], p[:, 1], psi, speed, kap, acc])
        w0[6 * k : 7 * k - 1] = sig
        return w0

    def _unpack(
        self, w: np.ndarray, obj: float, stats: dict[str, Any], dt: float, s: int
    ) -> NlpSolution:
        k = self.cfg.num_knots
        x, y, psi, v, kap, acc = (w[i * k : (i + 1) * k] for i in range(6))
        t = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
        n = np.stack([-t[:, 1], t[:, 0]], axis=-1)
        found = bool(stats.get("success", False)) and bool(np.isfinite(w).all())
        return NlpSolution(
            xy=np.stack([x, y], axis=-1),
            yaw=psi,
            speed=v,
            curvature=kap,
            lon_accel=acc,
            velocity=v[:, None] * t,
            accel=acc[:, None] * t + (v**2 * kap)[:, None] * n,
            slack=w[7 * k - 1 : 7 * k - 1 + (s + 2) * (k - 1)].reshape(s + 2, k - 1, order="F"),
            found=found,
            status=str(stats.get("return_status", "error")),
            objective=obj,
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=dt,
        )
