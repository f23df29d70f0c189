"""Config objects: frozen dataclasses that round-trip to the files described in ``schemas/``."""
