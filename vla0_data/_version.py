"""The version of vla0-data, below every module that records it (manifests, export reports, --version)."""

__version__ = "0.1.0"
