"""The ``vla0-data`` command line: one module per command over the Python API (see ``app.py``)."""
