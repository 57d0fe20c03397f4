"""vision domain."""
