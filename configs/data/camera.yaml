# DataConfig (ppad_opt/data/data_config.py): camera perception at VAD-tiny resolution.
image_size: [360, 640] # [px] (H, W), 0.4 x 1600 x 900 (VAD-tiny)
mean_rgb: [0.485, 0.456, 0.406] # [-] ImageNet RGB mean on [0, 1] (torchvision; = VAD img_norm_cfg / 255)
std_rgb: [0.229, 0.224, 0.225] # [-] ImageNet RGB std on [0, 1]
queue_length: 2 # [keyframes] previous frames for temporal BEV (VAD queue_length 3 = 2 + current)
perception: camera # camera | oracle
max_agents: 128 # [-] padded agent slots, nearest kept
max_map_vectors: 100 # [-] padded map slots (VAD map_num_vec)
agent_range_m: [15.0, 30.0] # [m] |x|, |y| half extents of kept agents (VAD pc_range)
load_images: true
