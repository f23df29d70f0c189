"""The pure core of the VLA-0 method: no I/O, vectorised numpy, deterministic."""
