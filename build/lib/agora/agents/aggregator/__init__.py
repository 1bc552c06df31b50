"""The Map Aggregator (3.2.2)."""
