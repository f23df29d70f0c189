"""The ``vla0-data`` command line: a thin layer over ``vla0_data.jobs``."""
