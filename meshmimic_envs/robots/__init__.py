"""Robot models. Only the Unitree G1 (29 DoF) for now: :mod:`meshmimic_envs.robots.g1`."""
