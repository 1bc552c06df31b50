"""Drivers: the robot's hardware interface (simulated or real)."""
