"""Cross-cutting service plumbing: settings, database, auth, errors, broker, metrics."""
