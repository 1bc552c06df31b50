"""agora wire schemas: message dataclasses and one msgpack codec.

Importing this package registers every message type.
"""

from agora.schemas import coalition, common, compute, mapping, robot, sim  # noqa: F401  (registration)
from agora.schemas.codec import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, SchemaError, decode, encode, registered

__all__ = ["MAX_PAYLOAD_BYTES", "SCHEMA_VERSION", "SchemaError", "decode", "encode", "registered"]
