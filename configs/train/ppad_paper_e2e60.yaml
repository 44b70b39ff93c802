# TrainConfig (learned/training/train_config.py): `ppad_paper` (configs/train/ppad_paper.yaml), the first part of
# the paper's best schedule (Table 1, second PPAD row): the whole network, every loss but the
# noisy branch (zeta_2 0), 60 epochs. Then the 12-epoch fine-tune with noisy trajectories:
#   ppad train --config configs/train/ppad_paper_e2e60.yaml
#   ppad train --config configs/train/ppad_paper_noisy12.yaml
model:
  name: ppad # ego_mlp | ppad
  ego_mlp:
    hidden_dims: [256, 256] # [channels]
    status_slots: [VX, VY, AX, AY, YAW_RATE, LENGTH, WIDTH, CAN_SPEED, CURVATURE] # EgoStatusIndex
    use_past: true # feed the past ego positions
    past_steps: 2 # [0.5 s steps] P
    num_steps: 6 # [0.5 s steps] T
    dropout: 0.0 # [-]
    plan_l1_weight: 1.0 # [-] eq. 7
  ppad:
    perception: camera # camera | oracle (GT agents/map as tokens, no images)
    planner: iterative # iterative (PPAD) | one_shot (VAD-like, Table 4 row 1)
    camera:
      backbone:
        depth: 50 # [-] ResNet 18 | 34 | 50
        base_width: 64 # [channels] stem / layer1 width (torchvision 64)
        out_stages: [2, 3, 4] # [-] returned ResNet stages (1-based; strides 4, 8, 16, 32)
        frozen_stages: 1 # [-] -1 none, 0 stem, k stem + layer1..k
        norm_eval: true # BN layers stay in eval mode
        weights_path: null # local ImageNet state dict (torchvision names) or null; never downloaded
      fpn:
        out_channels: 256 # [channels] FPN width (= bev.embed_dims)
        num_outs: 4 # [-] FPN levels (= bev.num_levels)
        relu_before_extra_convs: false # mmdet option
      bev:
        grid:
          x_range_m: [-15.0, 15.0] # [m] BEV extent, planning frame x (right); VAD pc_range
          y_range_m: [-30.0, 30.0] # [m] BEV extent, y (forward)
          bev_h: 200 # [cells] along y
          bev_w: 200 # [cells] along x
          pillar_z_m: [-1.5, -0.5, 0.5, 1.5] # [m] pillar heights projected into the cameras (ground ~ -1.84; VAD's 4 points over z -2..2)
        embed_dims: 256 # [channels] C
        num_layers: 6 # [-] decoder / encoder layers
        num_heads: 8 # [-] attention heads
        tsa_points: 4 # [-] temporal self-attention points per head
        sca_points: 8 # [-] spatial cross-attention points per head and level (multiple of the heights)
        ffn_dims: 512 # [channels] feed-forward width
        dropout: 0.1 # [-]
        num_cams: 6 # [-] cameras
        num_levels: 4 # [-] camera feature levels
        ego_status_in_bev: false # CAN bus into the BEV queries (off: no ego-status shortcut)
      pad_divisor: 32 # [px] images padded to a multiple (mmdet 32)
      history_grad: false # gradients through the previous frames (BEVFormer: no)
    detection:
      embed_dims: 256 # [channels] C
      num_queries: 300 # [-] agent queries (VAD 300)
      num_layers: 6 # [-] decoder / encoder layers
      num_heads: 8 # [-] attention heads
      num_points: 4 # [-] points per query / map element
      ffn_dims: 512 # [channels] feed-forward width
      dropout: 0.1 # [-]
      num_classes: 10 # [-]
    map:
      embed_dims: 256 # [channels] C
      num_vectors: 100 # [-] map instance queries (VAD 100)
      num_points: 20 # [-] points per query / map element
      num_layers: 6 # [-] decoder / encoder layers
      num_heads: 8 # [-] attention heads
      num_deform_points: 4 # [-] deformable points per head
      ffn_dims: 512 # [channels] feed-forward width
      dropout: 0.1 # [-]
      num_classes: 3 # [-]
    oracle:
      embed_dims: 256 # [channels] C
      hidden_dims: 256 # [channels]
    prediction_planning:
      embed_dims: 256 # [channels] C
      num_heads: 8 # [-] attention heads
      num_agent_modes: 6 # [-] K motion modes per agent
      num_ego_modes: 3 # [-] one per command (RIGHT, LEFT, STRAIGHT)
      num_steps: 6 # [0.5 s steps] T
      num_iterations: 6 # [-] prediction-planning iterations (6, 3 or 2; Table 6)
      key_object_attention: true # hierarchical key-object masks (Table 4)
      key_object_ranges_m: [.inf, 15.0, 7.5] # [m] mask ranges (paper: inf, 15, 7.5)
      key_object_shared_layers: false # one attention layer for all ranges (true) or one per range
      interactions:
        agent_agent: true # agents <- agents self-attention in each prediction process
        ego_agent: true # EA interaction (Table 5)
        map: true
        bev: true # BEV interaction (Table 5)
      bev_points: 4 # [-] deformable points per head into the BEV
      dropout: 0.1 # [-]
      ego_status_in_planner: false # ego status MLP into the ego queries (off by default)
    detection_loss:
      cls_weight: 2.0 # [-] loss weight
      bbox_weight: 0.25 # [-] loss weight
      match_cls_cost: 2.0 # [-] Hungarian cost weight
      match_bbox_cost: 0.25 # [-] Hungarian cost weight
      alpha: 0.25 # [-] focal alpha
      gamma: 2.0 # [-] focal gamma
      code_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2] # [-] per box slot (CX CY W L CZ H SIN COS VX VY)
    map_loss:
      cls_weight: 2.0 # [-] loss weight
      pts_weight: 1.0 # [-] loss weight
      dir_weight: 0.005 # [-] loss weight
      match_cls_cost: 2.0 # [-] Hungarian cost weight
      match_pts_cost: 1.0 # [-] Hungarian cost weight
      alpha: 0.25 # [-] focal alpha
      gamma: 2.0 # [-] focal gamma
    motion_loss:
      traj_weight: 0.2 # [-] loss weight
      cls_weight: 0.2 # [-] loss weight
      alpha: 0.25 # [-] focal alpha
      gamma: 2.0 # [-] focal gamma
    planning_loss:
      plan_l1_weight: 1.0 # [-] eq. 7
      collision_weight: 1.0 # [-] lambda_3
      boundary_weight: 1.0 # [-] lambda_4
      direction_weight: 0.5 # [-] lambda_5
      use_ca_collision: true # confidence-aware collision loss (false: VAD's best-mode loss)
      detach_confidence: false # no gradient to the mode confidences from the collision loss
      detach_perception: false # no gradient to agent / map positions from the constraint losses
      agent_score_thresh: 0.5 # [-] agents below this detection score are ignored (VAD 0.5)
      vehicle_max_label: 4 # [-] DetectionClass indices <= this are vehicles (VAD)
      collision_dist_thresh_m: 3.0
      x_dis_thresh_m: 1.5
      y_dis_thresh_m: 3.0
      map_score_thresh: 0.5 # [-] map elements below this score are ignored (VAD 0.5)
      boundary_class: 2 # [-] MapClass.BOUNDARY
      boundary_dist_thresh_m: 1.0
      divider_class: 0 # [-] MapClass.DIVIDER
      direction_dist_thresh_m: 2.0
      static_motion_thresh_m: 1.0
    weights:
      agent: 1.0 # [-] lambda_1 on detection
      motion: 1.0 # [-] lambda_1 on motion
      map: 1.0
      plan: 0.6 # [-] zeta_1 (clean branch)
      noisy: 0.0 # [-] zeta_2 (noisy branch)
    noisy_trajectory:
      enabled: false # noisy-trajectory branch (paper 3.4)
      noise_std_m: 0.5 # [m] per coordinate
    plan_score_threshold: 0.0 # [-] detections below it are not planner keys
data:
  train_cache: data/nuscenes/cache/train
  val_cache: data/nuscenes/cache/val
  data:
    image_size: [720, 1280] # [px] (H, W)
    mean_rgb: [0.485, 0.456, 0.406] # [-] ImageNet RGB mean on [0, 1]
    std_rgb: [0.229, 0.224, 0.225] # [-] ImageNet RGB std on [0, 1]
    queue_length: 3 # [keyframes] previous frames for temporal BEV
    perception: camera # camera | oracle (GT agents/map as tokens, no images)
    max_agents: 128 # [-] padded agent slots
    max_map_vectors: 100 # [-] padded map slots
    agent_range_m: [15.0, 30.0] # [m] |x|, |y| of kept agents
    load_images: true
  batch_size: 1 # [samples] per process
  num_workers: 4 # [-] DataLoader workers
  in_memory: false
  only_full_future: false
  allow_train_on_val: false # true: train even if train and val are the same split / share samples
optimizer:
  lr: 0.0002 # [-] peak AdamW lr (VAD 2e-4)
  weight_decay: 0.01 # [-]
  betas: [0.9, 0.999] # [-]
  eps: 1.0e-08 # [-]
  backbone_lr_factor: 0.1 # [-] VAD 0.1
  grad_clip_norm: 35.0 # [-] VAD 35
  grad_accum_steps: 1 # [micro-batches] per optimizer step
schedule:
  max_steps: null # [optimizer steps]
  max_epochs: 60 # [epochs]
  warmup_steps: 500 # [optimizer steps]
  warmup_ratio: 0.3333333333333333 # [-]
  min_lr_ratio: 0.001 # [-]
logging:
  log_every: 50 # [optimizer steps]
  val_every: 0 # [optimizer steps] 0: at the end
  checkpoint_every: 2000 # [optimizer steps] 0: at the end
  keep_checkpoints: 3 # [-]
  tensorboard: true
  progress: true
distributed:
  backend: auto
  find_unused_parameters: false
device: auto # auto | cpu | cuda
cpu_threads: null # [-] torch intra-op threads (null: default)
bf16: true # bf16 autocast (CUDA only)
seed: 0
deterministic: false
max_nonfinite_steps: 10 # [optimizer steps] skipped before the run stops
init_from: null
init_strict: true
frozen_prefixes: []
output_dir: out/train/ppad_paper_e2e60
