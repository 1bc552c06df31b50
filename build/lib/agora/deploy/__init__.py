"""agora: deploy."""
