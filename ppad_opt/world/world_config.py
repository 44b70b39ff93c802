"""Configuration of the procedural world (mirrored by `configs/world/*.yaml`).

Sources for the defaults are named next to each field; see
../shared/research/world_facts.md for nuScenes class sizes, calibrations and IDM values.
"""

from dataclasses import dataclass, field
from typing import Literal


@dataclass(frozen=True)
class RoadMapConfig:
    """The generated road network.

    grid: (columns, rows) of intersections; spacing drawn per grid gap in [min, max] metres.
    """

    grid: tuple[int, int] = (4, 4)
    spacing_m: tuple[float, float] = (65.0, 105.0)
    jitter_m: float = 8.0
    origin_m: tuple[float, float] = (150.0, 150.0)  # SW corner of the network in the canvas
    drop_edge_prob: float = 0.12  # interior grid edges removed (T junctions, corners)
    curve_prob: float = 0.35  # roads drawn as a bend instead of a straight line
    curve_angle_deg: tuple[float, float] = (12.0, 28.0)  # tangent deviation at the ends
    arterial_prob: float = 0.5  # grid lines with 2 lanes per direction (else 1)
    lane_width_m: tuple[float, float] = (3.3, 3.7)  # typical urban lanes [m]
    parking_prob: float = 0.5  # roads with a kerb-side parking strip on both sides
    parking_width_m: float = 2.4
    sidewalk_width_m: float = 3.0
    crossing_width_m: float = 4.0  # zebra extent along the road
    crossing_prob: float = 0.85  # intersection arms with a zebra crossing
    midblock_crossing_prob: float = 0.3  # roads longer than 80 m with a mid-block crossing
    speed_limit_mps: tuple[float, float] = (11.2, 13.9)  # 25 mph Boston .. 50 km/h
    corner_radius_m: float = 5.0  # kerb radius at intersection corners


@dataclass(frozen=True)
class DriverConfig:
    """Intelligent Driver Model (Treiber) and lane-change parameters of one driver class.

    Defaults follow nuPlan's IDM agents / highway-env (world_facts.md §5), softened for urban
    driving. Each vehicle draws its own desired-speed factor and headway from the ranges.
    """

    speed_factor: tuple[float, float] = (0.85, 1.05)  # desired speed / lane speed limit
    headway_s: tuple[float, float] = (1.2, 1.8)  # IDM T [s]
    min_gap_m: float = 2.0  # IDM s0 [m]
    max_accel_mps2: float = 1.5  # IDM a [m/s^2]
    comfort_decel_mps2: float = 2.0  # IDM b [m/s^2]
    max_decel_mps2: float = 7.0  # physical braking limit [m/s^2]
    max_lateral_accel_mps2: float = 2.0  # speed on curves: v <= sqrt(a_lat / kappa)
    lane_change_duration_s: float = 3.5
    lane_change_safe_decel_mps2: float = 2.5  # MOBIL b_safe for the new follower
    discretionary_gain_mps: float = 1.5  # leader this much slower than desired -> overtake
    keep_lane_prob: float = 0.8  # pick the manoeuvre from the current lane when it offers it


@dataclass(frozen=True)
class TrafficConfig:
    """Who is on the map and how they behave.

    Densities are per kilometre of lane (vehicles) / sidewalk (pedestrians).
    """

    vehicles_per_lane_km: float = 10.0
    vehicle_mix: dict[str, float] = field(
        default_factory=lambda: {
            "vehicle.car": 0.78,
            "vehicle.truck": 0.07,
            "vehicle.bus.rigid": 0.04,
            "vehicle.motorcycle": 0.05,
            "vehicle.bicycle": 0.04,
            "vehicle.construction": 0.02,
        }
    )
    parked_fraction: float = 0.6  # of the kerb-side parking spots
    parked_mix: dict[str, float] = field(
        default_factory=lambda: {
            "vehicle.car": 0.80,
            "vehicle.truck": 0.07,
            "vehicle.trailer": 0.04,
            "vehicle.construction": 0.02,
            "vehicle.motorcycle": 0.04,
            "vehicle.bicycle": 0.03,
        }
    )
    construction_zones: int = 3  # parking-strip stretches with cones, barriers, a vehicle
    pedestrians_per_sidewalk_km: float = 30.0
    pedestrian_speed_mps: tuple[float, float] = (1.0, 1.6)  # walking speed (world_facts §5)
    pedestrian_wait_prob: float = 0.3  # chance to stand a few seconds at a node
    jaywalk_prob: float = 0.03  # chance per sidewalk edge of crossing mid-block
    turn_probs: tuple[float, float, float] = (0.5, 0.25, 0.25)  # straight, left, right
    driver: DriverConfig = field(default_factory=DriverConfig)
    warmup_s: float = 10.0  # simulated before the first keyframe so queues exist


@dataclass(frozen=True)
class EgoExpertConfig:
    """The ego expert: the same driver model, a route that turns often, interactions near it."""

    turn_probs: tuple[float, float, float] = (0.1, 0.45, 0.45)  # straight, left, right
    driver: DriverConfig = field(
        default_factory=lambda: DriverConfig(
            speed_factor=(0.9, 1.0), headway_s=(1.4, 1.6), keep_lane_prob=0.4
        )
    )
    parking_road_prob: float = 0.7  # start on a road with kerb-side parking (showcase room)
    showcase: bool = True  # a construction zone and a trailer parked 15-40 m ahead, a bus,
    # a motorcycle and a bicycle in traffic nearby: every detection class near the ego


@dataclass(frozen=True)
class SensorConfig:
    """Rendered cameras and simulated LiDAR.

    Cameras use the nuScenes n015 calibration (world_facts.md §2) with intrinsics scaled from
    1600 x 900 to `image_width` x round(900 * image_width / 1600).
    """

    image_width: int = 400
    jpeg_quality: int = 90
    lidar_beams: int = 32  # HDL-32E
    lidar_elevation_deg: tuple[float, float] = (-30.67, 10.67)  # HDL-32E vertical FOV
    lidar_azimuth_steps: int = 1080  # rays per beam per revolution
    lidar_max_range_m: float = 70.0
    lidar_sweeps_per_keyframe: int = 1  # non-key LiDAR sweeps between keyframes (0..4)

    @property
    def image_height(self) -> int:
        return round(900 * self.image_width / 1600)


@dataclass(frozen=True)
class EgoVehicleConfig:
    """The ego car (nuScenes Renault Zoe; VAD's planning box 1.85 x 4.084 m)."""

    length_m: float = 4.084
    width_m: float = 1.85
    height_m: float = 1.56
    wheelbase_m: float = 2.588
    rear_axle_to_center_m: float = 1.44  # LiDAR at +0.94 m, box centre 0.5 m ahead of it (VAD)
    steering_ratio: float = 15.0  # steering-wheel angle / road-wheel angle


@dataclass(frozen=True)
class WorldConfig:
    """A world preset: which map, how many scenes, how they are rendered and exported."""

    name: str = "demo"
    version: Literal["v1.0-mini", "v1.0-trainval"] = "v1.0-trainval"
    location: Literal[
        "boston-seaport",
        "singapore-onenorth",
        "singapore-hollandvillage",
        "singapore-queenstown",
    ] = "boston-seaport"
    num_train_scenes: int = 10
    num_val_scenes: int = 4
    scene_duration_s: float = 20.0  # nuScenes scenes are 20 s
    sim_dt_s: float = 0.1
    keyframe_every: int = 5  # 2 Hz keyframes at 0.1 s steps
    # nuScenes' 20 s clips were picked for interesting driving; likewise a scene whose ego
    # travels less than this is drawn again (up to curation_attempts times) [m]
    min_ego_travel_m: float = 40.0
    curation_attempts: int = 6
    road_map: RoadMapConfig = field(default_factory=RoadMapConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    ego_expert: EgoExpertConfig = field(default_factory=EgoExpertConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    ego_vehicle: EgoVehicleConfig = field(default_factory=EgoVehicleConfig)
