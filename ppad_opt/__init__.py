"""ppad-opt: the shared core, the data and evaluation packages and the jobs that compose them.

At the top only the core that `learned` and `refine` build on (`types`, `geometry`, `boxes`,
`config` with `strict_yaml`, `kinematics`, `atomic`, `outputs`, `stage_marker`,
`refine_status`) and `cli`. Packages: `world` (the procedural nuScenes world), `data` (devkit
loading, the cache, the Dataset), `plans` (the plans file), `planners`, `metrics`,
`evaluation` (`ppad eval`), `report`, `viz` and `jobs` (plan, refine, demo, bench).

Importing this package never imports torch; the torch-facing parts (dataset, jobs) import it
themselves, so the numpy-only `refine` package can depend on the core.
"""

__version__ = "0.1.0"
