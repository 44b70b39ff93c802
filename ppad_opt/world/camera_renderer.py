"""The 6-camera renderer of the procedural world: textured ground plane, sky, shaded boxes.

Images are (H, W, 3) uint8 **BGR** (OpenCV order: write them with `cv2.imwrite`), of
`SensorConfig.image_width x image_height` with the rig's scaled intrinsics.

Method. The ground is the plane z = 0, so its image is a homography of the top-down
`GroundTexture`: image pixel -> ego-frame ground point (fixed per camera, the rig is rigid)
-> map point (ego pose) -> texture pixel, one `cv2.warpPerspective` per camera. Pixels whose
ray points at or above the horizon (the image of the plane at infinity) show a sky gradient
instead of the mirrored ground, and distant ground fades into haze (texture border: a far
terrain colour). Boxes are then painted as shaded cuboids (`box_painter`). Everything that
depends only on the rig (sky, haze weights, pixel -> ground homographies) is precomputed.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from ppad_opt.geometry import invert_rigid, rigid_transform, se2_matrix, yaw_to_quaternion
from ppad_opt.world.box_classes import class_color, detection_class_of
from ppad_opt.world.box_painter import build_quads, draw_quads
from ppad_opt.world.ground_texture import GroundTexture, paint_ground_texture
from ppad_opt.world.road_map import RoadMap
from ppad_opt.world.sensor_rig import CAMERA_CHANNELS, BoxSet, CameraCalibration, SensorRig
from ppad_opt.world.world_config import SensorConfig

__all__ = ["CameraRenderer", "class_color", "detection_class_of", "mosaic"]

HORIZON_BGR = (228, 214, 200)
ZENITH_BGR = (200, 146, 92)
SKY_GRADIENT_RAD = 0.35  # elevation at which the sky reaches the zenith colour
HAZE_BGR = (188, 186, 180)  # colour distant ground fades to
FAR_GROUND_BGR = (96, 118, 104)  # ground beyond the texture
FOG_START_M, FOG_SCALE_M = 25.0, 120.0  # haze weight 1 - exp(-(d - start) / scale)
# Far ground is minified strongly along the viewing direction (a row spans z^2 / (h f) metres
# at depth z): rows that see ground beyond FAR_SUPERSAMPLE_M are sampled FAR_ROW_SAMPLES times
# per row and averaged (anisotropic filtering along the image columns).
FAR_SUPERSAMPLE_M = 15.0
FAR_ROW_SAMPLES = 3


@dataclass(frozen=True)
class _View:
    """Precomputed rig-only quantities of one camera (H x W image).

    ground_from_pix: (3, 3) homography pixel (u, v, 1) -> ego ground (x, y, 1) [m], shifted
    so that row 0 is image row `row_ground`; row_near: rows row_ground .. row_near - 1 see
    far ground and are supersampled; sky: (row_ground, W, 3) uint8 rows that are all sky;
    blend_a (R, W, 1), blend_b (R, W, 3) uint16: rows row_ground .. row_ground + R - 1
    composite as (ground * a + b) / 256 (sky: a = 0; haze: a = 256 (1 - fog)); rows below
    are plain ground.
    """

    calib: CameraCalibration
    ego_from_cam: np.ndarray
    ground_from_pix: np.ndarray
    row_ground: int
    row_near: int
    sky: np.ndarray
    blend_a: np.ndarray
    blend_b: np.ndarray


def _make_view(calib: CameraCalibration) -> _View:
    """Per-pixel rays of one camera -> sky mask and gradient, haze weights, ground homography."""
    w, h = calib.width, calib.height
    ego_from_cam = calib.ego_from_sensor
    rot, t = ego_from_cam[:3, :3], ego_from_cam[:3, 3]
    if t[2] <= 0:
        raise ValueError(f"{calib.channel}: camera height must be > 0, got {t[2]}")
    ray_from_pix = rot @ np.linalg.inv(calib.intrinsics)  # pixel -> ego-frame ray direction
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.stack([uu, vv, np.ones_like(uu)], axis=-1) @ ray_from_pix.T  # (H, W, 3)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    dz = rays[..., 2]
    sky_px = dz >= -1e-6
    t_sky = np.clip(np.arcsin(np.clip(dz, 0.0, 1.0)) / SKY_GRADIENT_RAD, 0.0, 1.0)[..., None]
    sky = (1.0 - t_sky) * np.asarray(HORIZON_BGR) + t_sky * np.asarray(ZENITH_BGR)
    ground_dist = t[2] * np.hypot(rays[..., 0], rays[..., 1]) / np.maximum(-dz, 1e-9)
    fog = 1.0 - np.exp(-np.maximum(ground_dist - FOG_START_M, 0.0) / FOG_SCALE_M)
    a = np.where(sky_px, 0.0, np.rint(256.0 * (1.0 - fog)))
    b = np.where(sky_px[..., None], 256.0 * sky, (256.0 - a)[..., None] * np.asarray(HAZE_BGR))
    rows_with_ground = np.flatnonzero((~sky_px).any(axis=1))
    row_ground = int(rows_with_ground[0]) if len(rows_with_ground) else h
    blended_rows = np.flatnonzero((a != 256).any(axis=1))
    row_end = int(blended_rows[-1]) + 1 if len(blended_rows) else row_ground
    far_rows = np.flatnonzero((~sky_px & (ground_dist > FAR_SUPERSAMPLE_M)).any(axis=1))
    row_near = max(int(far_rows[-1]) + 1 if len(far_rows) else row_ground, row_ground)
    # ground point = t_xy - t_z * d_xy / d_z, homogeneous in the ray d
    lift = np.array([[-t[2], 0.0, t[0]], [0.0, -t[2], t[1]], [0.0, 0.0, 1.0]])
    shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, float(row_ground)], [0.0, 0.0, 1.0]])
    return _View(
        calib=calib,
        ego_from_cam=ego_from_cam,
        ground_from_pix=lift @ ray_from_pix @ shift,
        row_ground=row_ground,
        row_near=row_near,
        sky=np.rint(sky[:row_ground]).astype(np.uint8),
        blend_a=a[row_ground:row_end, :, None].astype(np.uint16),
        blend_b=np.rint(b[row_ground:row_end] + 128.0).astype(np.uint16),
    )


class CameraRenderer:
    """Renders the rig's 6 cameras of a RoadMap world with boxes in it.

    texture: a prebuilt GroundTexture of `road_map` (e.g. shared with the LiDAR); painted at
    10 px/m if omitted.
    """

    def __init__(
        self,
        road_map: RoadMap,
        rig: SensorRig,
        cfg: SensorConfig,
        texture: GroundTexture | None = None,
    ) -> None:
        for cam in rig.cameras:
            if (cam.width, cam.height) != (cfg.image_width, cfg.image_height):
                raise ValueError(
                    f"{cam.channel}: rig image size {cam.width}x{cam.height} does not match "
                    f"the config's {cfg.image_width}x{cfg.image_height}"
                )
        self.road_map = road_map
        self.rig = rig
        self.cfg = cfg
        self.texture = texture if texture is not None else paint_ground_texture(road_map)
        self._views = [_make_view(cam) for cam in rig.cameras]

    def render(self, ego_xy: np.ndarray, ego_yaw: float, boxes: BoxSet) -> dict[str, np.ndarray]:
        """All cameras at ego pose (x, y [m], yaw [rad]) in the map -> channel: (H, W, 3) BGR.

        boxes: map-frame BoxSet (bottom of each box at centre_z - h/2).
        """
        x, y = (float(v) for v in np.asarray(ego_xy, dtype=np.float64).reshape(2))
        tex_from_ego = self.texture.pixel_from_map @ se2_matrix(np.array(x), y, float(ego_yaw))
        map_from_ego = rigid_transform(
            yaw_to_quaternion(np.array(float(ego_yaw))), np.array([x, y, 0.0])
        )
        quads = build_quads(boxes)
        out: dict[str, np.ndarray] = {}
        for view in self._views:
            img = self._ground(view, tex_from_ego)
            cam_from_map = invert_rigid(map_from_ego @ view.ego_from_cam)
            draw_quads(img, quads, cam_from_map, view.calib.intrinsics)
            out[view.calib.channel] = img
        return out

    def _ground(self, view: _View, tex_from_ego: np.ndarray) -> np.ndarray:
        """Sky, hazy far ground and the warped ground texture of one camera -> (H, W, 3)."""
        w, h = view.calib.width, view.calib.height
        img = np.empty((h, w, 3), dtype=np.uint8)
        r0 = view.row_ground
        img[:r0] = view.sky
        if r0 < h:
            tex_from_pix = tex_from_ego @ view.ground_from_pix
            rn = view.row_near
            if rn > r0:  # far band: FAR_ROW_SAMPLES sub-rows per row, then a box filter
                k = FAR_ROW_SAMPLES
                sub = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 / k, 0.5 / k - 0.5], [0.0, 0.0, 1.0]])
                fine = self._warp(tex_from_pix @ sub, w, k * (rn - r0))
                cv2.resize(fine, (w, rn - r0), dst=img[r0:rn], interpolation=cv2.INTER_AREA)
            if rn < h:
                shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, float(rn - r0)], [0.0, 0.0, 1.0]])
                self._warp(tex_from_pix @ shift, w, h - rn, dst=img[rn:])
            r1 = r0 + len(view.blend_a)
            band = img[r0:r1].astype(np.uint16)
            band *= view.blend_a
            band += view.blend_b
            img[r0:r1] = band >> 8
        return img

    def _warp(
        self, tex_from_pix: np.ndarray, w: int, h: int, dst: np.ndarray | None = None
    ) -> np.ndarray:
        """Sample the texture at pixels (u, v) of a w x h image through a (3, 3) homography."""
        return cv2.warpPerspective(
            self.texture.image,
            tex_from_pix,
            (w, h),
            dst=dst,
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=FAR_GROUND_BGR,
        )


MOSAIC_LAYOUT: tuple[tuple[str, ...], ...] = (
    ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"),
    ("CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT"),
)


def mosaic(images: dict[str, np.ndarray]) -> np.ndarray:
    """The 6 images as one (2H, 3W, 3) picture: front row left to right, back row as seen
    looking backwards (back-right, back, back-left), so neighbouring images continue."""
    missing = set(CAMERA_CHANNELS) - set(images)
    if missing:
        raise KeyError(f"mosaic: missing channels {sorted(missing)}")
    return np.concatenate(
        [np.concatenate([images[c] for c in row], axis=1) for row in MOSAIC_LAYOUT], axis=0
    )
