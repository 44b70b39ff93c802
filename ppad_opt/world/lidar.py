"""The LiDAR simulator: an HDL-32E-like spinning scanner ray-cast against ground and boxes.

Rays: `lidar_beams` elevations evenly spaced over `lidar_elevation_deg` (beam / ring 0 is the
lowest) x `lidar_azimuth_steps` azimuths, azimuth k at 2 pi k / steps counter-clockwise from
the LIDAR_TOP +x axis (x right, y forward, z up). All rays start at the sensor origin
(rig `ego_from_lidar`, ~1.84 m above the ground). Each ray returns its first hit among the
ground plane z = 0 (map frame) and the boxes (exact ray / oriented-box slab test) within
`lidar_max_range_m`, or nothing. Box tests only touch the rays inside each box's azimuth and
elevation window, so a scan costs ~ (rays) + (rays that can reach a box).

Intensity: ground 5..15 (brighter on painted markings when a GroundTexture is given, else
falling with range); boxes `box_classes.CLASS_INTENSITY` x (0.75 + 0.25 |cos incidence|).
"""

import numpy as np

from ppad_opt.geometry import invert_rigid, rigid_transform, yaw_to_quaternion
from ppad_opt.world.box_classes import class_intensity
from ppad_opt.world.ground_texture import GroundTexture
from ppad_opt.world.sensor_rig import BoxSet, LidarScan, SensorRig
from ppad_opt.world.world_config import SensorConfig

_GROUND, _NONE = -1, -2  # hit ids of rays that end on the ground / return nothing
_WINDOW_MARGIN_RAD = np.deg2rad(1.0)  # elevation window slack (sensor tilt, footprint bound)
_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


class LidarSimulator:
    """Ray-casts one sweep per call. ground: optional texture for marking-aware intensity."""

    def __init__(
        self, rig: SensorRig, cfg: SensorConfig, ground: GroundTexture | None = None
    ) -> None:
        lo, hi = cfg.lidar_elevation_deg
        if cfg.lidar_beams < 1 or cfg.lidar_azimuth_steps < 1 or not hi >= lo:
            raise ValueError(
                f"LidarSimulator: need beams, azimuth steps >= 1 and elevation lo <= hi, got "
                f"{cfg.lidar_beams}, {cfg.lidar_azimuth_steps}, {cfg.lidar_elevation_deg}"
            )
        self.cfg = cfg
        self.ground = ground
        self.ego_from_lidar = rig.ego_from_lidar
        self.elevation = np.deg2rad(np.linspace(lo, hi, cfg.lidar_beams))  # (B,)
        self.azimuth_step = 2.0 * np.pi / cfg.lidar_azimuth_steps
        az = np.arange(cfg.lidar_azimuth_steps) * self.azimuth_step
        ce = np.cos(self.elevation)
        # (N_az, B, 3) unit directions in the LIDAR_TOP frame
        self.directions = np.stack(
            [
                np.cos(az)[:, None] * ce[None, :],
                np.sin(az)[:, None] * ce[None, :],
                np.broadcast_to(np.sin(self.elevation), (len(az), len(ce))),
            ],
            axis=-1,
        )

    def scan(self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet) -> LidarScan:
        """One sweep at ego pose (x, y [m], yaw [rad]) in the map, against map-frame boxes.

        Returns points (N, 5) float32 in LIDAR_TOP (x, y, z [m], intensity, ring), ordered
        azimuth-major; hits_per_box (A,) int64; visible_fraction (A,) float64.
        """
        xy = np.asarray(ego_xy, dtype=np.float64).reshape(2)
        map_from_ego = rigid_transform(
            yaw_to_quaternion(np.array(float(ego_yaw))), np.array([*xy, 0.0])
        )
        map_from_lidar = map_from_ego @ self.ego_from_lidar
        rot_ml, origin = map_from_lidar[:3, :3], map_from_lidar[:3, 3]
        max_range = self.cfg.lidar_max_range_m

        dz = self.directions @ rot_ml[2]  # map-frame z of each direction
        with np.errstate(divide="ignore"):
            t_ground = np.where(dz < -1e-9, -origin[2] / dz, np.inf)
        t_best = np.where(t_ground <= max_range, t_ground, np.inf)
        hit = np.where(np.isfinite(t_best), _GROUND, _NONE)
        cos_inc = np.abs(dz)

        n = len(boxes)
        aimed = np.zeros(n, dtype=np.int64)
        if n:
            centers = np.asarray(boxes.center, dtype=np.float64).reshape(n, 3)
            yaws = np.asarray(boxes.yaw, dtype=np.float64).reshape(n)
            half = np.asarray(boxes.size_wlh, dtype=np.float64).reshape(n, 3)[:, [1, 0, 2]] / 2
            lidar_from_map = invert_rigid(map_from_lidar)
            rot_lm = lidar_from_map[:3, :3]
            c_l = centers @ rot_lm.T + lidar_from_map[:3, 3]
            cy, sy, zero, one = np.cos(yaws), np.sin(yaws), np.zeros(n), np.ones(n)
            yaw_rot = np.stack([cy, -sy, zero, sy, cy, zero, zero, zero, one], -1).reshape(n, 3, 3)
            box_rot = rot_lm @ yaw_rot  # (A, 3, 3) box -> LIDAR_TOP
            origin_box = -np.einsum("aji,aj->ai", box_rot, c_l)  # sensor in each box frame
            for a, az_idx, b0, b1 in self._windows(c_l, box_rot, half, origin_box, max_range):
                d_box = self.directions[az_idx, b0:b1] @ box_rot[a]  # (n_az, nb, 3) box frame
                t_box, axis = _slab(origin_box[a], d_box, half[a])
                reach = (t_box <= max_range) & (t_box < t_ground[az_idx, b0:b1])
                aimed[a] = int(np.count_nonzero(reach))
                win_best = t_best[az_idx, b0:b1]
                better = reach & (t_box < win_best)
                if better.any():
                    t_best[az_idx, b0:b1] = np.where(better, t_box, win_best)
                    hit[az_idx, b0:b1] = np.where(better, a, hit[az_idx, b0:b1])
                    cos_box = np.abs(np.take_along_axis(d_box, axis[..., None], -1)[..., 0])
                    cos_inc[az_idx, b0:b1] = np.where(better, cos_box, cos_inc[az_idx, b0:b1])

        valid = hit != _NONE
        ids, t = hit[valid], t_best[valid]
        xyz = self.directions[valid] * t[:, None]
        intensity = self._intensity(ids, t, cos_inc[valid], xyz, map_from_lidar, boxes)
        ring = np.broadcast_to(np.arange(self.cfg.lidar_beams), hit.shape)[valid]
        points = np.concatenate([xyz, intensity[:, None], ring[:, None]], axis=1).astype(np.float32)
        hits_per_box = np.bincount(ids[ids >= 0], minlength=n).astype(np.int64)
        visible = np.where(aimed > 0, hits_per_box / np.maximum(aimed, 1), 0.0)
        return LidarScan(points, hits_per_box, visible)

    def _windows(
        self,
        center: np.ndarray,
        box_rot: np.ndarray,
        half: np.ndarray,
        origin_box: np.ndarray,
        max_range: float,
    ) -> list[tuple[int, np.ndarray, int, int]]:
        """Rays that can reach each box: [(box index, azimuth indices, beam start, stop)].

        center: (A, 3) LIDAR_TOP; box_rot: (A, 3, 3) box -> LIDAR_TOP; half: (A, 3) half
        l, w, h [m]; origin_box: (A, 3) the sensor in each box frame. Boxes out of range or
        of every beam are left out. The azimuth extremes of a box seen from outside its
        footprint lie at its corners (exact window); from inside, every azimuth is kept. The
        elevation window bounds the box by its nearest footprint distance and z extent.
        """
        corners = center[:, None, :] + np.einsum("kj,aj,aij->aki", _CORNER_SIGNS, half, box_rot)
        r_min = np.hypot(*np.maximum(np.abs(origin_box[:, :2]) - half[:, :2], 0.0).T)
        inside = r_min < 1e-6
        az_c = np.arctan2(center[:, 1], center[:, 0])
        az_rel = np.arctan2(corners[..., 1], corners[..., 0]) - az_c[:, None]
        az_rel = (az_rel + np.pi) % (2 * np.pi) - np.pi
        k0 = np.floor((az_c + az_rel.min(1)) / self.azimuth_step).astype(np.int64)
        k1 = np.ceil((az_c + az_rel.max(1)) / self.azimuth_step).astype(np.int64)
        z_lo, z_hi = corners[..., 2].min(1), corners[..., 2].max(1)
        r_far = np.hypot(corners[..., 0], corners[..., 1]).max(1)
        el_lo = np.where(inside, -np.pi / 2, np.arctan2(z_lo, np.where(z_lo < 0, r_min, r_far)))
        el_hi = np.where(inside, np.pi / 2, np.arctan2(z_hi, np.where(z_hi > 0, r_min, r_far)))
        b0 = np.searchsorted(self.elevation, el_lo - _WINDOW_MARGIN_RAD, side="left")
        b1 = np.searchsorted(self.elevation, el_hi + _WINDOW_MARGIN_RAD, side="right")
        n_az = len(self.directions)
        out = []
        for a in np.flatnonzero((r_min <= max_range) & (b1 > b0)):
            if inside[a] or k1[a] - k0[a] + 1 >= n_az:
                az_idx = np.arange(n_az)
            else:
                az_idx = np.arange(k0[a], k1[a] + 1) % n_az
            out.append((int(a), az_idx, int(b0[a]), int(b1[a])))
        return out

    def _intensity(
        self,
        ids: np.ndarray,
        t: np.ndarray,
        cos_inc: np.ndarray,
        xyz: np.ndarray,
        map_from_lidar: np.ndarray,
        boxes: BoxSet,
    ) -> np.ndarray:
        """(N,) intensity of returns with hit ids (N,) (-1 ground, else box index)."""
        out = np.empty(len(ids), dtype=np.float64)
        on_ground = ids < 0
        if self.ground is not None:
            g_xy = xyz[on_ground] @ map_from_lidar[:2, :3].T + map_from_lidar[:2, 3]
            lum = self.ground.sample(g_xy).astype(np.float64).mean(axis=-1) / 255.0
            out[on_ground] = 5.0 + 10.0 * lum
        else:
            out[on_ground] = 5.0 + 10.0 * np.exp(-t[on_ground] / 25.0)
        if len(boxes):
            base = np.array([class_intensity(c) for c in boxes.category])
            b = ids[~on_ground]
            out[~on_ground] = base[b] * (0.75 + 0.25 * cos_inc[~on_ground])
        return np.round(out, 1)


def _slab(origin: np.ndarray, d: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray / axis-aligned box [-half, half] (box frame) from origin (3,) along d (..., 3).

    Returns (entry distance (...) [m], inf on a miss or from inside; entry axis (...) int).
    """
    safe = np.where(np.abs(d) < 1e-12, 1e-12, d)
    inv = 1.0 / safe
    t1 = (-half - origin) * inv
    t2 = (half - origin) * inv
    t_near_axes = np.minimum(t1, t2)
    t_near = t_near_axes.max(axis=-1)
    t_far = np.maximum(t1, t2).min(axis=-1)
    hit = (t_far >= t_near) & (t_near > 0.0)
    return np.where(hit, t_near, np.inf), t_near_axes.argmax(axis=-1)
