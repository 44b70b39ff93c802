"""Training: config and data, the trainer, optimizer, schedule, checkpoints (with checksums and
completion markers), export, distributed helpers, RNG, validation and logging; `python -m
learned.training.train` is the runner.
"""
