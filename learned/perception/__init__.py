"""Camera perception: ResNet + FPN, deformable attention, the BEVFormer encoder (TSA, SCA) and the
oracle scene (ground truth as tokens).
"""
