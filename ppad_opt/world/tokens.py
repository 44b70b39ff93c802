"""Deterministic record tokens and the official nuScenes static tables.

Tokens of generated records are md5 digests of a seed-namespaced key, so the same world
(namespace) always gets the same tokens and two worlds never share one:

    make_token("demo-seed0", "sample", "scene-0061", 3)  ->  32 lower-case hex digits

Map-expansion records use the UUID spelling of the same digest (8-4-4-4-12 with hyphens), as
the real map files do. The category / attribute / visibility / sensor tables carry the official
v1.0 tokens and texts (../shared/research/world_facts.md §1), so category and attribute tokens
mean the same in our dataroots as in a user's nuScenes copy.
"""

import hashlib

__all__ = [
    "ATTRIBUTE_TABLE",
    "ATTRIBUTE_TOKENS",
    "CATEGORY_TABLE",
    "CATEGORY_TOKENS",
    "SENSOR_TABLE",
    "SENSOR_TOKENS",
    "VISIBILITY_TABLE",
    "make_token",
    "make_uuid_token",
]


def make_token(namespace: str, *parts: object) -> str:
    """32-hex token: md5 of ``namespace`` and ``parts`` joined by '/' (parts via ``str``)."""
    if not namespace:
        raise ValueError("make_token: namespace must be a non-empty string")
    key = "/".join([namespace, *(str(p) for p in parts)])
    return hashlib.md5(key.encode("utf-8")).hexdigest()


def make_uuid_token(namespace: str, *parts: object) -> str:
    """The token of ``make_token`` spelled as a UUID (8-4-4-4-12), for map-expansion records."""
    h = make_token(namespace, *parts)
    return f"{h[:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:]}"


# (name, token, description): the 23 records of the v1.0 detection-release category.json.
CATEGORY_TABLE: tuple[tuple[str, str, str], ...] = (
    ("human.pedestrian.adult", "1fa93b757fc74fb197cdd60001ad8abf", "Adult subcategory."),
    ("human.pedestrian.child", "b1c6de4c57f14a5383d9f963fbdcb5cb", "Child subcategory."),
    (
        "human.pedestrian.wheelchair",
        "b2d7c6c701254928a9e4d6aac9446d79",
        "Wheelchairs. If a person is in the wheelchair, include in the annotation.",
    ),
    (
        "human.pedestrian.stroller",
        "6a5888777ca14867a8aee3fe539b56c4",
        "Strollers. If a person is in the stroller, include in the annotation.",
    ),
    (
        "human.pedestrian.personal_mobility",
        "403fede16c88426885dd73366f16c34a",
        "A small electric or self-propelled vehicle, e.g. skateboard, segway, or scooters, on "
        "which the person typically travels in a upright position. Driver and (if applicable) "
        "rider should be included in the bounding box along with the vehicle.",
    ),
    ("human.pedestrian.police_officer", "bb867e2064014279863c71a29b1eb381", "Police officer."),
    (
        "human.pedestrian.construction_worker",
        "909f1237d34a49d6bdd27c2fe4581d79",
        "Construction worker",
    ),
    (
        "animal",
        "63a94dfa99bb47529567cd90d3b58384",
        "All animals, e.g. cats, rats, dogs, deer, birds.",
    ),
    (
        "vehicle.car",
        "fd69059b62a3469fbaef25340c0eab7f",
        "Vehicle designed primarily for personal use, e.g. sedans, hatch-backs, wagons, vans, "
        "mini-vans, SUVs and jeeps. If the vehicle is designed to carry more than 10 people use "
        "vehicle.bus. If it is primarily designed to haul cargo use vehicle.truck.",
    ),
    (
        "vehicle.motorcycle",
        "dfd26f200ade4d24b540184e16050022",
        "Gasoline or electric powered 2-wheeled vehicle designed to move rapidly (at the speed "
        "of standard cars) on the road surface. This category includes all motorcycles, vespas "
        "and scooters.",
    ),
    (
        "vehicle.bicycle",
        "fc95c87b806f48f8a1faea2dcc2222a4",
        "Human or electric powered 2-wheeled vehicle designed to travel at lower speeds either "
        "on road surface, sidewalks or bike paths.",
    ),
    (
        "vehicle.bus.bendy",
        "003edbfb9ca849ee8a7496e9af3025d4",
        "Bendy bus subcategory. Annotate each section of the bendy bus individually.",
    ),
    ("vehicle.bus.rigid", "fedb11688db84088883945752e480c2c", "Rigid bus subcategory."),
    (
        "vehicle.truck",
        "6021b5187b924d64be64a702e5570edf",
        "Vehicles primarily designed to haul cargo including pick-ups, lorrys, trucks and "
        "semi-tractors. Trailers hauled after a semi-tractor should be labeled as vehicle.trailer",
    ),
    (
        "vehicle.construction",
        "5b3cd6f2bca64b83aa3d0008df87d0e4",
        "Vehicles primarily designed for construction. Typically very slow moving or "
        "stationary. Cranes and extremities of construction vehicles are only included in "
        "annotations if they interfere with traffic. Trucks used to haul rocks or building "
        "materials are considered vehicle.truck rather than construction vehicles.",
    ),
    (
        "vehicle.emergency.ambulance",
        "732cce86872640628788ff1bb81006d4",
        "All types of ambulances.",
    ),
    (
        "vehicle.emergency.police",
        "7b2ff083a64e4d53809ae5d9be563504",
        "All types of police vehicles including police bicycles and motorcycles.",
    ),
    (
        "vehicle.trailer",
        "90d0f6f8e7c749149b1b6c3a029841a8",
        "Any vehicle trailer, both for trucks, cars and bikes.",
    ),
    (
        "movable_object.barrier",
        "653f7efbb9514ce7b81d44070d6208c1",
        "Temporary road barrier placed in the scene in order to redirect traffic. Commonly used "
        "at construction sites. This includes concrete barrier, metal barrier and water barrier. "
        "No fences.",
    ),
    (
        "movable_object.trafficcone",
        "85abebdccd4d46c7be428af5a6173947",
        "All types of traffic cone.",
    ),
    (
        "movable_object.pushable_pullable",
        "d772e4bae20f493f98e15a76518b31d7",
        "Objects that a pedestrian may push or pull. For example dolleys, wheel barrows, "
        "garbage-bins, or shopping carts.",
    ),
    (
        "movable_object.debris",
        "063c5e7f638343d3a7230bc3641caf97",
        "Movable object that is left on the driveable surface that is too large to be driven "
        "over safely, e.g tree branch, full trash bag etc.",
    ),
    (
        "static_object.bicycle_rack",
        "0a30519ee16a4619b4f4acfe2d78fb55",
        "Area or device intended to park or secure the bicycles in a row. It includes all the "
        "bikes parked in it and any empty slots that are intended for parking bikes.",
    ),
)

# (name, token, description): attribute.json, in the order of scene_log.ATTRIBUTE_NAMES.
ATTRIBUTE_TABLE: tuple[tuple[str, str, str], ...] = (
    ("vehicle.moving", "cb5118da1ab342aa947717dc53544259", "Vehicle is moving."),
    (
        "vehicle.stopped",
        "c3246a1e22a14fcb878aa61e69ae3329",
        "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move.",
    ),
    (
        "vehicle.parked",
        "58aa28b1c2a54dc88e169808c07331e3",
        "Vehicle is stationary (usually for longer duration) with no immediate intent to move.",
    ),
    (
        "cycle.with_rider",
        "a14936d865eb4216b396adae8cb3939c",
        "There is a rider on the bicycle or motorcycle.",
    ),
    (
        "cycle.without_rider",
        "5a655f9751944309a277276b8f473452",
        "There is NO rider on the bicycle or motorcycle.",
    ),
    (
        "pedestrian.sitting_lying_down",
        "03aa62109bf043afafdea7d875dd4f43",
        "The human is sitting or lying down.",
    ),
    ("pedestrian.standing", "4d8821270b4a47e3a8a300cbec48188e", "The human is standing."),
    ("pedestrian.moving", "ab83627ff28b465b85c427162dec722f", "The human is moving."),
)

# (token, level, description): visibility.json; the token is the string '1'..'4'.
VISIBILITY_TABLE: tuple[tuple[str, str, str], ...] = (
    ("1", "v0-40", "visibility of whole object is between 0 and 40%"),
    ("2", "v40-60", "visibility of whole object is between 40 and 60%"),
    ("3", "v60-80", "visibility of whole object is between 60 and 80%"),
    ("4", "v80-100", "visibility of whole object is between 80 and 100%"),
)

# (channel, modality, token): sensor.json, the 12 sensors of the nuScenes rig.
SENSOR_TABLE: tuple[tuple[str, str, str], ...] = (
    ("CAM_FRONT", "camera", "725903f5b62f56118f4094b46a4470d8"),
    ("CAM_BACK", "camera", "ce89d4f3050b5892b33b3d328c5e82a3"),
    ("CAM_BACK_LEFT", "camera", "a89643a5de885c6486df2232dc954da2"),
    ("CAM_FRONT_LEFT", "camera", "ec4b5d41840a509984f7ec36419d4c09"),
    ("CAM_FRONT_RIGHT", "camera", "2f7ad058f1ac5557bf321c7543758f43"),
    ("CAM_BACK_RIGHT", "camera", "ca7dba2ec9f95951bbe67246f7f2c3f7"),
    ("LIDAR_TOP", "lidar", "dc8b396651c05aedbb9cdaae573bb567"),
    ("RADAR_FRONT", "radar", "47fcd48f71d75e0da5c8c1704a9bfe0a"),
    ("RADAR_FRONT_RIGHT", "radar", "232a6c4dc628532e81de1c57120876e9"),
    ("RADAR_FRONT_LEFT", "radar", "1f69f87a4e175e5ba1d03e2e6d9bcd27"),
    ("RADAR_BACK_LEFT", "radar", "df2d5b8be7be55cca33c8c92384f2266"),
    ("RADAR_BACK_RIGHT", "radar", "5c29dee2f70b528a817110173c2e71b9"),
)

CATEGORY_TOKENS: dict[str, str] = {name: token for name, token, _ in CATEGORY_TABLE}
ATTRIBUTE_TOKENS: dict[str, str] = {name: token for name, token, _ in ATTRIBUTE_TABLE}
SENSOR_TOKENS: dict[str, str] = {channel: token for channel, _, token in SENSOR_TABLE}
