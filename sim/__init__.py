"""agora: sim."""
