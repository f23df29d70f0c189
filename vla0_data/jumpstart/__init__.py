"""Jump-start RL (VLAJS): a VLA-0 policy as a sparse, transient teacher for PPO."""
