"""assembly domain."""
