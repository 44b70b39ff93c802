"""The learned PPAD network, its losses and training loop (torch). Never imports `refine`.

- `perception`: ResNet + FPN, deformable attention, the BEVFormer encoder (`camera_bev`) and
  `oracle_scene` (ground truth as tokens);
- `heads`: detection and map heads, the vector decoder, Hungarian matching, their losses;
- `planning`: scene tokens, key-object attention, the iterative prediction-planning module,
  the one-shot head, the planning and motion losses;
- `models`: `PPAD` and its config, the ego-MLP baseline, `build_model`, the model interface
  (`model_api`: `PlanningModel`, `LossOutput`), predictions, and `planner.CheckpointPlanner`
  for inference;
- `training`: `train_config.TrainConfig` -> `trainer.train(cfg, resume)` -> `TrainResult`, with
  data, optimizer, schedule, checkpoints (checksums, `DONE.json`), export, distributed, RNG,
  validation and logging; `python -m learned.training.train` is the (torchrun) runner;
- `bench`: the network's benchmarks for `ppad bench model`.
"""
