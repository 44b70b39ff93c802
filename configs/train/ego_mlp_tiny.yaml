# TrainConfig (learned/training/train_config.py): ego_mlp sized for tests on the `tiny` world (CPU,
# seconds). Tests override data.train_cache / data.val_cache / output_dir.
model:
  name: ego_mlp
  ego_mlp:
    hidden_dims: [32, 32] # [-] hidden layer widths
    status_slots: [VX, VY, AX, AY, YAW_RATE, LENGTH, WIDTH, CAN_SPEED, CURVATURE] # EgoStatusIndex
    use_past: true # feed the 2 past ego positions [m]
    past_steps: 2 # [0.5 s steps] P of the cache
    num_steps: 6 # [0.5 s steps] T of the cache (3 s)
    dropout: 0.1 # [-] on, so that resume tests cover the RNG state
    plan_l1_weight: 1.0 # [-] VAD loss_plan_reg weight
  ppad: null # the PPAD tree (configs/train/ppad_*.yaml); unused by ego_mlp
data:
  train_cache: out/tiny/cache/train
  val_cache: out/tiny/cache/val
  data:
    image_size: [90, 160] # [px] (H, W)
    mean_rgb: [0.485, 0.456, 0.406] # [-] ImageNet RGB mean on [0, 1]
    std_rgb: [0.229, 0.224, 0.225] # [-] ImageNet RGB std on [0, 1]
    queue_length: 0 # [keyframes]
    perception: oracle # camera | oracle
    max_agents: 4 # [-] padded agent slots
    max_map_vectors: 4 # [-] padded map slots
    agent_range_m: [15.0, 30.0] # [m] |x|, |y| half extents of kept agents
    load_images: false
  batch_size: 2 # [samples] per process and micro-batch
  num_workers: 0 # [-] DataLoader workers
  in_memory: false
  only_full_future: false
  allow_train_on_val: false # true: train even if train and val are the same split / share samples
optimizer:
  lr: 1.0e-3 # [-] peak AdamW lr
  weight_decay: 0.01 # [-]
  betas: [0.9, 0.999] # [-]
  eps: 1.0e-8 # [-]
  backbone_lr_factor: 0.1 # [-]
  grad_clip_norm: 35.0 # [-] max global gradient L2 norm
  grad_accum_steps: 1 # [micro-batches] per optimizer step
schedule:
  max_steps: 20 # [optimizer steps]
  max_epochs: null # [epochs] the run ends at max_steps or max_epochs, the earlier; null: no limit
  warmup_steps: 5 # [optimizer steps]
  warmup_ratio: 0.3333333333333333 # [-] lr factor at step 0
  min_lr_ratio: 1.0e-3 # [-] final cosine lr factor
logging:
  log_every: 5 # [optimizer steps]
  val_every: 10 # [optimizer steps] 0: only at the end
  checkpoint_every: 10 # [optimizer steps] 0: only at the end
  keep_checkpoints: 3 # [-]
  tensorboard: false
  progress: false
distributed:
  backend: auto # auto | gloo | nccl
  find_unused_parameters: false
device: cpu # auto | cpu | cuda
cpu_threads: 1 # [-] torch intra-op threads (null: torch default); 1 suits a small MLP
bf16: false # CUDA only
seed: 0
deterministic: false
max_nonfinite_steps: 10 # [optimizer steps]
init_from: null
init_strict: true
frozen_prefixes: []
output_dir: out/train/ego_mlp_tiny
