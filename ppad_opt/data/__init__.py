"""The data pipeline: nuScenes dataroot -> SampleRecord cache -> torch batches.

- `dataroot`: layout checks and `open_dataroot` (devkit NuScenes / NuScenesMap / CAN bus);
- `ego`, `agents`, `map_vectors`: the per-keyframe ground truth (pure numpy / shapely);
- `converter`: `convert(...)` (`ppad convert`), configured by `convert_config.ConvertConfig`;
- `cache` + `record_arrays`: the manifest-checked, pickle-free cache and `open_cache`;
- `dataset` + `batch` (the only modules importing torch), configured by
  `data_config.DataConfig`: `PlanningDataset`, `collate`, `Batch`.

Nothing is imported here, so `import ppad_opt.data.cache` pulls in neither torch nor the
devkit's plotting dependencies through this package.
"""
