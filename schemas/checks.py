"""Pure checks of what a value on the wire may physically be (docs/architecture.md, the trust model).

Generic, floor-independent checks used by the codec (``spec(check=...)``) on
every decode: integers within int64, covariances symmetric positive
semi-definite and not absurdly large. Each returns ``None`` for a good value or
a sentence saying what is wrong; the codec turns that into a
:class:`~agora.schemas.codec.SchemaError` naming the field. Checks that need the
floor (poses on it, local-map indices in its grid) belong to the service that
knows the floor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
MAX_VARIANCE_M2 = 1e6
"""Largest location variance any robot could report [m^2] (a 1 km standard deviation, on an indoor floor)."""
SYMMETRY_TOLERANCE = 1e-9
"""Relative asymmetry a covariance may have from floating-point rounding (C + J C J^T)."""


def int64(value: int) -> str | None:
    """Integers travel as int64 (msgpack carries up to uint64; nothing here counts that far)."""
    if not INT64_MIN <= value <= INT64_MAX:
        return f"{value} is outside the int64 range"
    return None


def covariance(value: Any) -> str | None:
    """A (..., 2, 2) stack of covariances [m^2]: each symmetric, positive semi-definite, variances at most
    :data:`MAX_VARIANCE_M2`. ``None`` (an optional field left out) passes."""
    if value is None:
        return None
    c = np.asarray(value, dtype=np.float64)
    if c.shape[-2:] != (2, 2):
        return f"expected (..., 2, 2) covariances, got shape {c.shape}"
    a, b, b2, d = c[..., 0, 0], c[..., 0, 1], c[..., 1, 0], c[..., 1, 1]
    scale = np.abs(a) + np.abs(d)
    tol = SYMMETRY_TOLERANCE * scale + 1e-300
    if np.any(np.abs(b - b2) > tol):
        return "is not symmetric"
    if np.any(a < -tol) or np.any(d < -tol):
        return "has a negative variance: not positive semi-definite"
    if np.any(a * d - b * b2 < -SYMMETRY_TOLERANCE * scale * scale):
        return "has a negative determinant: not positive semi-definite"
    if np.any(np.maximum(a, d) > MAX_VARIANCE_M2):
        return f"has a variance above {MAX_VARIANCE_M2:g} m^2, which no robot on a floor could have"
    return None
