"""The fixed layout of the refinement QP: variable indices, row families and CSC patterns.

Variables z (n = 6K + (S + 2)(K-1)), per axis c in (x, y) and knot k = 0..K-1
(dt = knot_dt_s): position p_c,k [m], velocity v_c,k [m/s], acceleration a_c,k [m/s^2]
(piecewise jerk, Apollo style), then one slack per collision slot and knot (S, K-1) [m] and
one per boundary side (left, right) and knot (2, K-1) [m]: a knot that needs slack relaxes
only itself.

Rows, in order (`RowLayout`; per axis x then y inside a family): ``initial`` (6: p, v, a at
k = 0), ``dyn_pos`` (2 (K-1): p_{k+1} - p_k - v_k dt - a_k dt^2/3 - a_{k+1} dt^2/6 = 0),
``dyn_vel`` (2 (K-1): v_{k+1} - v_k - (a_k + a_{k+1}) dt/2 = 0), ``speed`` / ``lon_accel`` /
``lat_accel`` (K-1 each, knots 1..K-1), ``yaw_rate`` (2 (K-1): +-n . a - omega t . v, left
then right), ``heading`` (2 (K-1): the velocity cone, left then right side), ``jerk``
(4 (K-1): a_{k+1} - a_k on the 4 world directions `JERK_DIRECTIONS`, every interval, in
acceleration units: the jerk times dt),
``trust`` (2 (K-1): p_c,k), ``collision`` (S (K-1): h . p_k + s_slot,k), ``boundary``
(2 R (K-1), (side, row, knot) order: g . p_k + s_side,k, R = boundary_rows segments per side),
``slack`` ((S + 2)(K-1): s >= 0). Every row keeps its entries in every sample (explicit zeros
stay), so `osqp.OSQP.update(Px=, Ax=)` applies: the data vectors are filled in COO order and
permuted into the CSC pattern (`to_csc_data`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["JERK_DIRECTIONS", "ProblemLayout", "RowLayout", "layout_for"]

_ANGLES = np.pi / 4 * np.arange(4)
# (4, 2) world directions of the jerk octagon rows: 0, 45, 90, 135 deg
JERK_DIRECTIONS: np.ndarray = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=-1)
JERK_DIRECTIONS.setflags(write=False)

ROW_FAMILIES: tuple[str, ...] = (
    "initial",
    "dyn_pos",
    "dyn_vel",
    "speed",
    "lon_accel",
    "lat_accel",
    "yaw_rate",
    "heading",
    "jerk",
    "trust",
    "collision",
    "boundary",
    "slack",
)
# the soft rows read SOFT_ROW_SCALE (h . p + s) >= SOFT_ROW_SCALE b: in decimetres, so OSQP's
# absolute tolerance (row units) holds them to a tenth of it in metres; their multipliers
# reach w_slack_linear, and a shortfall costs that much per metre
SOFT_ROW_SCALE = 10.0
# the rows every accepted answer must meet to accept_tolerance (`hard_rows`): all but the
# soft ones and the slack signs (a slack below 0 only tightens its row: it is clipped at 0)
CONTRACT_FAMILIES: tuple[str, ...] = tuple(
    f for f in ROW_FAMILIES if f not in ("collision", "boundary", "slack")
)


@dataclass(frozen=True)
class RowLayout:
    """Row family -> slice of rows of A, in `ROW_FAMILIES` order."""

    slices: dict[str, slice]

    def __getitem__(self, family: str) -> slice:
        return self.slices[family]


@dataclass(frozen=True, eq=False)  # identity hash: layouts are cached per (K, S, R)
class ProblemLayout:
    """Indices and CSC patterns of the QP for K knots, S collision slots and R boundary rows
    per side (module docstring).

    p / v / a: (2, K) int variable index of position / velocity / acceleration per axis and
    knot; s_coll: (S, K-1) and s_bnd: (2, K-1) slack indices per slot / side and knot 1..K-1;
    boundary_rows: segments per side and knot. rows: the row families.
    A_coo_rows / A_coo_cols: the entries of A in COO order (family by family, row by row);
    A_perm: CSC data = COO data[A_perm]; likewise P (upper triangle). hard_rows: (m,) bool,
    the rows of `CONTRACT_FAMILIES` (what an accepted answer must meet).
    """

    num_knots: int
    num_slots: int
    boundary_rows: int
    n: int
    m: int
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    s_coll: np.ndarray
    s_bnd: np.ndarray
    rows: RowLayout
    hard_rows: np.ndarray
    A_indptr: np.ndarray
    A_indices: np.ndarray
    A_perm: np.ndarray
    A_coo_offsets: dict[str, tuple[int, int, int]]  # family -> (start, rows, entries per row)
    P_indptr: np.ndarray
    P_indices: np.ndarray
    P_perm: np.ndarray
    P_coo_rows: np.ndarray
    P_coo_cols: np.ndarray
    initial_cols: np.ndarray  # (6,) the variables of the ``initial`` rows, in row order
    A_cols: np.ndarray  # (nnz_A,) column of each CSC entry (fast products, `matvec_A`)
    P_cols: np.ndarray  # (nnz_P,) column of each CSC entry of the upper triangle

    def matvec_A(self, data: np.ndarray, z: np.ndarray) -> np.ndarray:
        """(m,) A z for A's CSC data in the fixed pattern (no sparse matrix is built)."""
        return np.bincount(self.A_indices, weights=data * z[self.A_cols], minlength=self.m)

    def quad_P(self, data: np.ndarray, z: np.ndarray) -> float:
        """z' P_sym z for the upper-triangular CSC data of P (off-diagonals counted twice)."""
        w = data * z[self.P_indices] * z[self.P_cols]
        return float(w @ self._P_twice)

    @functools.cached_property
    def _P_twice(self) -> np.ndarray:
        """(nnz_P,) 1 on P's diagonal entries, 2 off it (the lower triangle's copies)."""
        return np.where(self.P_indices != self.P_cols, 2.0, 1.0)

    def A_matrix(self, data: np.ndarray) -> sp.csc_matrix:
        """(m, n) CSC of A from its data in the fixed pattern."""
        return sp.csc_matrix((data, self.A_indices, self.A_indptr), shape=(self.m, self.n))

    def P_matrix(self, data: np.ndarray) -> sp.csc_matrix:
        """(n, n) upper-triangular CSC of P from its data in the fixed pattern."""
        return sp.csc_matrix((data, self.P_indices, self.P_indptr), shape=(self.n, self.n))

    def A_block(self, coo: np.ndarray, family: str) -> np.ndarray:
        """(rows, entries per row) writable view of `coo` (the A data in COO order)."""
        start, rows, per = self.A_coo_offsets[family]
        return coo[start : start + rows * per].reshape(rows, per)

    @property
    def pattern_key(self) -> tuple[int, int, int]:
        """Hashable identity of the sparsity pattern (a solver set up for it can be updated)."""
        return (self.num_knots, self.num_slots, self.boundary_rows)


def _csc_perm(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """CSC indptr, indices and the COO -> CSC permutation of unique (row, col) entries."""
    tag = np.arange(1, rows.shape[0] + 1, dtype=np.float64)
    csc = sp.coo_matrix((tag, (rows, cols)), shape=shape).tocsc()
    csc.sort_indices()
    assert csc.nnz == rows.shape[0], "duplicate entries in a fixed pattern"
    return csc.indptr.copy(), csc.indices.copy(), csc.data.astype(np.int64) - 1


@functools.lru_cache(maxsize=8)
def layout_for(num_knots: int, num_slots: int, boundary_rows: int = 2) -> ProblemLayout:
    """The layout for K = num_knots knots, S = num_slots collision slots and `boundary_rows`
    boundary segments per side and knot (cached)."""
    k_, s_, r_ = num_knots, num_slots, boundary_rows
    p = np.stack([np.arange(k_), 3 * k_ + np.arange(k_)])
    v, a = p + k_, p + 2 * k_
    s_coll = 6 * k_ + np.arange(s_ * (k_ - 1)).reshape(s_, k_ - 1)
    s_bnd = 6 * k_ + s_ * (k_ - 1) + np.arange(2 * (k_ - 1)).reshape(2, k_ - 1)
    n = 6 * k_ + (s_ + 2) * (k_ - 1)
    ks = np.arange(1, k_)  # knots with kinematic / soft rows
    kn = np.arange(k_ - 1)  # intervals
    fam_cols: dict[str, np.ndarray] = {}  # family -> (rows, entries per row) column indices
    fam_cols["initial"] = np.concatenate([p[:, :1], v[:, :1], a[:, :1]], axis=1).reshape(6, 1)
    fam_cols["dyn_pos"] = np.concatenate(
        [np.stack([p[c, kn + 1], p[c, kn], v[c, kn], a[c, kn], a[c, kn + 1]], 1) for c in range(2)]
    )
    fam_cols["dyn_vel"] = np.concatenate(
        [np.stack([v[c, kn + 1], v[c, kn], a[c, kn], a[c, kn + 1]], 1) for c in range(2)]
    )
    for fam, var in (("speed", v), ("lon_accel", a), ("lat_accel", a)):
        fam_cols[fam] = np.stack([var[0, ks], var[1, ks]], 1)
    yaw = np.stack([a[0, ks], a[1, ks], v[0, ks], v[1, ks]], 1)
    fam_cols["yaw_rate"] = np.concatenate([yaw, yaw])  # +side rows, then -side
    fam_cols["heading"] = np.concatenate([fam_cols["speed"]] * 2)  # +side rows, then -side
    # jerk rows: (interval, direction) order
    jerk = np.stack([a[0, kn + 1], a[0, kn], a[1, kn + 1], a[1, kn]], 1)
    fam_cols["jerk"] = np.repeat(jerk, 4, axis=0)
    fam_cols["trust"] = np.concatenate([p[0, ks], p[1, ks]])[:, None]
    kk = np.tile(ks, s_)
    fam_cols["collision"] = np.stack([p[0, kk], p[1, kk], s_coll.reshape(-1)], 1).reshape(-1, 3)
    side = np.repeat(np.arange(2), r_ * (k_ - 1))  # (side, row, knot) order
    kb = np.tile(ks, 2 * r_)
    fam_cols["boundary"] = np.stack([p[0, kb], p[1, kb], s_bnd[side, kb - 1]], 1)
    fam_cols["slack"] = np.concatenate([s_coll.reshape(-1), s_bnd.reshape(-1)])[:, None]
    slices, offsets, all_rows, all_cols = {}, {}, [], []
    row0 = coo0 = 0
    for fam in ROW_FAMILIES:
        shape = fam_cols[fam].shape
        cols = fam_cols[fam].reshape(shape[0], int(np.prod(shape[1:])))
        nr, per = cols.shape
        slices[fam] = slice(row0, row0 + nr)
        offsets[fam] = (coo0, nr, per)
        all_rows.append(np.repeat(np.arange(row0, row0 + nr), per))
        all_cols.append(cols.reshape(-1))
        row0 += nr
        coo0 += nr * per
    m = row0
    a_indptr, a_indices, a_perm = _csc_perm(
        np.concatenate(all_rows), np.concatenate(all_cols), (m, n)
    )
    hard = np.zeros(m, dtype=bool)
    for fam in CONTRACT_FAMILIES:
        hard[slices[fam]] = True
    # P (upper triangle): full diagonal, the (x_k, y_k) tracking pair, the (a_k, a_k+1) jerk pair
    pr = [np.arange(n), p[0, ks], a[0, kn], a[1, kn]]
    pc = [np.arange(n), p[1, ks], a[0, kn + 1], a[1, kn + 1]]
    p_rows, p_cols = np.concatenate(pr), np.concatenate(pc)
    p_indptr, p_indices, p_perm = _csc_perm(p_rows, p_cols, (n, n))
    return ProblemLayout(
        num_knots=k_,
        num_slots=s_,
        boundary_rows=r_,
        n=n,
        m=m,
        p=p,
        v=v,
        a=a,
        s_coll=s_coll,
        s_bnd=s_bnd,
        rows=RowLayout(slices),
        hard_rows=hard,
        A_indptr=a_indptr,
        A_indices=a_indices,
        A_perm=a_perm,
        A_coo_offsets=offsets,
        P_indptr=p_indptr,
        P_indices=p_indices,
        P_perm=p_perm,
        P_coo_rows=p_rows,
        P_coo_cols=p_cols,
        initial_cols=fam_cols["initial"].reshape(-1),
        A_cols=np.repeat(np.arange(n), np.diff(a_indptr)),
        P_cols=np.repeat(np.arange(n), np.diff(p_indptr)),
    )
