"""What the drive runs: self-contained C99 code of the verified sampled controller
(:mod:`.export`), written from the same objects verification simulated.
"""
