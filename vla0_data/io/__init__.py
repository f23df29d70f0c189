"""Readers and writers at the edges: files in, files out, validated against ``schemas/``."""
