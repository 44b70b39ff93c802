"""The models: PPAD and its config, the ego-MLP, their predictions, the model interface,
`build_model` and the checkpoint planner.
"""
