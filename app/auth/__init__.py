"""API tokens: who may call what."""
