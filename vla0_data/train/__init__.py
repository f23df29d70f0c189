"""Training on the shards with the VLA-0 recipe, and inference with a trained policy."""
