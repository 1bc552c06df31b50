"""agora: agents."""
