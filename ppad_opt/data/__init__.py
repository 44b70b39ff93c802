"""The data pipeline: nuScenes dataroot -> SampleRecord cache -> torch batches.

- `dataroot`: layout checks and `open_dataroot` (devkit NuScenes / NuScenesMap / CAN bus),
  tables read by `table_json` (errors name the file, line and column);
- `ego`, `agents`, `map_vectors`: the per-keyframe ground truth (pure numpy / shapely), yaws
  from `stable_atan2` (the same bits in every run and on every CPU);
- `converter`: `convert(...)` (`ppad convert`), configured by `convert_config.ConvertConfig`;
- `cache` + `record_arrays`: the manifest-checked, pickle-free cache and `open_cache`; the
  manifest's checksum of itself is `manifest_checksum`;
- `item`: a sample's model input from its records and images, as numpy (`item_arrays`,
  `queue_frames`, `prepare_image`): the one function the Dataset and the closed loop share;
- `dataset` + `batch` (the only modules importing torch), configured by
  `data_config.DataConfig`: `PlanningDataset`, `make_item`, `collate`, `Batch`.

Nothing is imported here, so `import ppad_opt.data.cache` pulls in neither torch nor the
devkit's plotting dependencies through this package.
"""
