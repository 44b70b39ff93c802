"""The jobs that compose the layers: plan, refine, demo, bench, and the checks every command makes
before it starts.
"""
