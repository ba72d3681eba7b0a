"""Stability of the sampled closed loop against the communication step (filled in below)."""
KNOWN_STABLE_STEP: dict = {}
