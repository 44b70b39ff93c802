# TrainConfig (learned/training/train_config.py): the AD-MLP-style ego-status baseline on the demo world.
# `ppad demo` writes the caches below; train with
#   ppad train --config configs/train/ego_mlp.yaml            (or python -m learned.training.train ...)
model:
  name: ego_mlp
  ego_mlp:
    hidden_dims: [256, 256] # [-] hidden layer widths
    status_slots: [VX, VY, AX, AY, YAW_RATE, LENGTH, WIDTH, CAN_SPEED, CURVATURE] # EgoStatusIndex
    use_past: true # feed the 2 past ego positions [m] (AD-MLP uses the ego history)
    past_steps: 2 # [0.5 s steps] P of the cache
    num_steps: 6 # [0.5 s steps] T of the cache (3 s)
    dropout: 0.0 # [-]
    plan_l1_weight: 1.0 # [-] VAD loss_plan_reg weight
  ppad: null # the PPAD tree (configs/train/ppad_*.yaml); unused by ego_mlp
data:
  train_cache: out/demo/cache/train
  val_cache: out/demo/cache/val
  data:
    image_size: [90, 160] # [px] (H, W); stored as the checkpoint's normalisation, unused here
    mean_rgb: [0.485, 0.456, 0.406] # [-] ImageNet RGB mean on [0, 1]
    std_rgb: [0.229, 0.224, 0.225] # [-] ImageNet RGB std on [0, 1]
    queue_length: 0 # [keyframes] no temporal queue: the MLP sees only the current ego status
    perception: oracle # camera | oracle; oracle: no images are loaded
    max_agents: 8 # [-] padded agent slots (unused by the MLP; small = fast collate)
    max_map_vectors: 8 # [-] padded map slots (unused by the MLP)
    agent_range_m: [15.0, 30.0] # [m] |x|, |y| half extents of kept agents (VAD pc_range)
    load_images: false
  batch_size: 32 # [samples] per process and micro-batch
  num_workers: 0 # [-] DataLoader workers
  in_memory: true # decode each sample once (400 small samples)
  only_full_future: false # false: train on all samples, missing future steps masked (VAD)
  allow_train_on_val: false # true: train even if train and val are the same split / share samples
optimizer:
  lr: 1.0e-3 # [-] peak AdamW lr (an MLP; VAD's network uses 2e-4)
  weight_decay: 0.01 # [-] VAD
  betas: [0.9, 0.999] # [-]
  eps: 1.0e-8 # [-]
  backbone_lr_factor: 0.1 # [-] VAD backbone lr_mult (the MLP has no backbone)
  grad_clip_norm: 35.0 # [-] max global gradient L2 norm (VAD grad_clip max_norm 35)
  grad_accum_steps: 1 # [micro-batches] per optimizer step
schedule:
  max_steps: 1500 # [optimizer steps] (125 epochs of 12 steps; val L1 is flat after ~500)
  max_epochs: null # [epochs] the run ends at max_steps or max_epochs, the earlier; null: no limit
  warmup_steps: 100 # [optimizer steps] linear warm-up (VAD: 500)
  warmup_ratio: 0.3333333333333333 # [-] lr factor at step 0 (VAD 1/3)
  min_lr_ratio: 1.0e-3 # [-] final cosine lr factor (VAD)
logging:
  log_every: 50 # [optimizer steps]
  val_every: 250 # [optimizer steps] 0: only at the end
  checkpoint_every: 500 # [optimizer steps] 0: only at the end
  keep_checkpoints: 3 # [-] newest step checkpoints kept
  tensorboard: true
  progress: true
distributed:
  backend: auto # auto (nccl on CUDA, gloo on CPU) | gloo | nccl
  find_unused_parameters: false
device: auto # auto | cpu | cuda
cpu_threads: 1 # [-] torch intra-op threads (null: torch default); 1 suits a small MLP
bf16: false # bf16 autocast (CUDA only)
seed: 0
deterministic: false
max_nonfinite_steps: 10 # [optimizer steps] skipped before the run stops
init_from: null # checkpoint whose model weights start this run
init_strict: true
frozen_prefixes: [] # parameter-name prefixes not trained
output_dir: out/train/ego_mlp
