"""`ppad eval`: per-sample evaluation of plans against a cache, metrics.json and the console
tables.
"""
