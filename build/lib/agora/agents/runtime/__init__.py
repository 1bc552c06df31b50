"""The actor runtime: a Zenoh bus, actors with bounded mailboxes, the key space."""
