"""Detection and map heads (DETR-style queries, vector decoder), Hungarian matching and their
losses.
"""
