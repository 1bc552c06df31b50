"""Motion planning for motion-constrained robots (4.2.4)."""
