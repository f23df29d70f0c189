"""``vla0-data stats``: exact, mergeable action statistics over action arrays or recordings."""
