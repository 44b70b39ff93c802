"""PPAD's prediction-planning: scene tokens, planning blocks, key-object attention, the iterative
module, the one-shot head and the planning and motion losses.
"""
