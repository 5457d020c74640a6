"""playback: humanoid arm, Lagrangian-network IK, pybullet replay, ball and rally (imports all stages before it)."""
