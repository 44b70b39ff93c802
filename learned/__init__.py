"""The learned PPAD network, its losses and training loop (torch). Never imports `refine`.

Training (any model): `train_config.TrainConfig` -> `trainer.train(cfg, resume)` ->
`TrainResult`; the pieces: `model_api` (the model interface, `LossOutput`), `models`
(`build_model`), `train_data` (datasets, resumable loaders), `optimizer` (AdamW groups),
`schedule` (warm-up + cosine), `checkpoint` (format, load with named mismatches), `rng`,
`distributed` (torchrun), `validation`, `train_log` (tqdm, TensorBoard, history.jsonl);
`train` is the `python -m learned.train` / torchrun runner. Models: `ego_mlp` (the AD-MLP-style
baseline). Inference: `planner.CheckpointPlanner`.
"""
