"""Benchmarks of the network for `ppad bench model`: deformable attention against its loop,
latency, training rate and size.
"""
