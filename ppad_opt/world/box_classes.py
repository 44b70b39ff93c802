"""How the sensor simulators see each object class: camera colour and LiDAR reflectivity.

Categories are nuScenes category names; they map to the 10 detection classes exactly as
nuscenes-devkit `category_to_detection_name` does (adult/child/construction_worker/
police_officer -> pedestrian, bus.bendy/rigid -> bus; wheelchair, stroller, personal_mobility,
animals, debris, pushable_pullable, bicycle_rack and emergency vehicles -> None).

Colours are **BGR** uint8 (OpenCV order), one hue per class spaced >= 24 degrees apart so a
detector can tell classes from pixels; the renderer shades them (brightness only) per face.
"""

import numpy as np

DETECTION_CLASSES: tuple[str, ...] = (
    "car",
    "truck",
    "bus",
    "trailer",
    "construction_vehicle",
    "pedestrian",
    "motorcycle",
    "bicycle",
    "traffic_cone",
    "barrier",
)

# category-name prefix -> detection class (first match wins; a prefix ends at a '.' boundary)
_PREFIXES: tuple[tuple[str, str], ...] = (
    ("vehicle.car", "car"),
    ("vehicle.truck", "truck"),
    ("vehicle.bus.bendy", "bus"),
    ("vehicle.bus.rigid", "bus"),
    ("vehicle.trailer", "trailer"),
    ("vehicle.construction", "construction_vehicle"),
    ("human.pedestrian.adult", "pedestrian"),
    ("human.pedestrian.child", "pedestrian"),
    ("human.pedestrian.construction_worker", "pedestrian"),
    ("human.pedestrian.police_officer", "pedestrian"),
    ("vehicle.motorcycle", "motorcycle"),
    ("vehicle.bicycle", "bicycle"),
    ("movable_object.trafficcone", "traffic_cone"),
    ("movable_object.barrier", "barrier"),
)

# class -> BGR colour (RGB name and hue in degrees in the comment)
CLASS_COLORS_BGR: dict[str, tuple[int, int, int]] = {
    "car": (200, 110, 40),  # blue, 214
    "truck": (30, 110, 220),  # orange, 26
    "bus": (20, 195, 210),  # yellow, 56
    "trailer": (185, 45, 180),  # magenta, 298
    "construction_vehicle": (40, 205, 140),  # yellow-green, 84
    "pedestrian": (40, 40, 200),  # red, 0
    "motorcycle": (200, 50, 125),  # purple, 270
    "bicycle": (200, 190, 40),  # cyan, 184
    "traffic_cone": (120, 40, 220),  # pink, 334
    "barrier": (120, 180, 40),  # green, 154
}
OTHER_COLOR_BGR = (150, 150, 150)  # categories outside the 10 detection classes

# class -> LiDAR reflectivity: intensity of a head-on return (grazing returns get 0.75 of it)
CLASS_INTENSITY: dict[str, float] = {
    "car": 60.0,
    "truck": 50.0,
    "bus": 55.0,
    "trailer": 45.0,
    "construction_vehicle": 40.0,
    "pedestrian": 28.0,
    "motorcycle": 70.0,
    "bicycle": 35.0,
    "traffic_cone": 100.0,  # retro-reflective sleeves
    "barrier": 80.0,
}
OTHER_INTENSITY = 30.0


def detection_class_of(category: str) -> str | None:
    """nuScenes category name (e.g. 'vehicle.bus.rigid') -> detection class ('bus') or None."""
    for prefix, cls in _PREFIXES:
        if category == prefix or category.startswith(prefix + "."):
            return cls
    return None


def class_color(category: str) -> np.ndarray:
    """(3,) uint8 BGR base colour of a nuScenes category (grey outside the 10 classes)."""
    cls = detection_class_of(category)
    return np.array(CLASS_COLORS_BGR[cls] if cls else OTHER_COLOR_BGR, dtype=np.uint8)


def class_intensity(category: str) -> float:
    """LiDAR intensity of a head-on return from an object of this category (20..100)."""
    cls = detection_class_of(category)
    return CLASS_INTENSITY[cls] if cls else OTHER_INTENSITY


def instance_brightness(instance_id: np.ndarray) -> np.ndarray:
    """(A,) int ids -> (A,) deterministic brightness factors in [0.85, 1.1] (a 32-bit hash)."""
    ids = np.asarray(instance_id).astype(np.int64).astype(np.uint64)
    h = (ids * np.uint64(2654435761)) & np.uint64(0xFFFFFFFF)
    h ^= h >> np.uint64(15)
    return 0.85 + 0.25 * (h & np.uint64(0xFFFF)).astype(np.float64) / 65535.0
