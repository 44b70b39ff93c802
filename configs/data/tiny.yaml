# DataConfig (ppad_opt/data/data_config.py): CPU-sized, for tests and `tiny` runs.
image_size: [90, 160] # [px] (H, W), 0.1 x 1600 x 900
mean_rgb: [0.485, 0.456, 0.406] # [-] ImageNet RGB mean on [0, 1] (torchvision)
std_rgb: [0.229, 0.224, 0.225] # [-] ImageNet RGB std on [0, 1]
queue_length: 1 # [keyframes] previous frames for temporal BEV
perception: camera # camera | oracle
max_agents: 32 # [-] padded agent slots, nearest kept
max_map_vectors: 32 # [-] padded map slots
agent_range_m: [15.0, 30.0] # [m] |x|, |y| half extents of kept agents (VAD pc_range)
load_images: true
