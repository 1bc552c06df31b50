"""agora: robot_core."""
