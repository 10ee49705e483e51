"""Chapter 2 bottle world: the real OpenBottle recordings (and, later, the pybullet sim)."""
