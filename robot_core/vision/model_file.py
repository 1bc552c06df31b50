"""The obstacle model as a versioned data file (thesis 4.2.3, figs. 4.5 and 4.6).

The thesis's training application generated C source that was compiled into
the robots; here the same content (lighting-group descriptions, and per group
the appearances of free floor and of obstacles) is a msgpack data file:

    {"format": "agora-obstacle-model", "version": 1,
     "grid": {...}, "params": {...}, "info": {...},
     "arrays": {name: [dtype, shape, raw bytes]}}

A file of another format or an unknown version is refused with a clear error;
so is one whose arrays do not fit together. Pure: ``dumps``/``loads`` turn a
model into bytes and back; reading and writing files is the caller's (the
robot actor, ``deploy``).
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

from agora.robot_core.vision.classifier import ClassifierParams, ObstacleModel
from agora.robot_core.vision.features import CellGrid

FORMAT = "agora-obstacle-model"
VERSION = 1
SUPPORTED_VERSIONS = (1,)
_ARRAYS = ("image_sigma", "group_descriptions", "group_images", "cell_sigma", "cell_weight", "prototypes",
           "prototype_group",
           "prototype_class", "prototype_counts")


class ModelFileError(ValueError):
    """A model file that cannot be used; the message says why."""


def dumps(model: ObstacleModel) -> bytes:
    arrays = {}
    for name in _ARRAYS:
        a = np.ascontiguousarray(getattr(model, name))
        arrays[name] = [a.dtype.str, list(a.shape), a.tobytes()]
    g, p = model.grid, model.params
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "grid": {"width_px": g.width_px, "height_px": g.height_px, "cell_w_px": g.cell_w_px, "cell_h_px": g.cell_h_px},
        "params": {"wc": p.wc, "wi": p.wi, "k_nearest": p.k_nearest, "confidence": p.confidence},
        "info": model.info,
        "arrays": arrays,
    }
    return msgpack.packb(doc, use_bin_type=True)


def _array(name: str, entry: Any) -> np.ndarray:
    try:
        dtype, shape, raw = entry
        dt = np.dtype(dtype)
        if dt.kind not in "fiub":
            raise ValueError(f"dtype {dtype} is not numeric")
        return np.frombuffer(raw, dtype=dt).reshape(shape).copy()
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"model array {name!r} is malformed: {exc}") from exc


def open_document(data: bytes, *, source: str, kind: str, format_name: str, versions: tuple[int, ...],
                  retrain: str) -> dict[str, Any]:
    """The msgpack document of a model file whose format and version this agora reads.

    kind: what the file should be ("obstacle model"), for the messages; retrain: the
    command that writes a current one. Raises ModelFileError saying why not.
    """
    try:
        doc = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except (msgpack.exceptions.ExtraData, msgpack.exceptions.FormatError, msgpack.exceptions.StackError,
            ValueError, TypeError) as exc:
        raise ModelFileError(f"{source}: not {_article(kind)} {kind} file ({exc})") from exc
    found = doc.get("format") if isinstance(doc, dict) else None
    if not isinstance(doc, dict) or found != format_name:
        raise ModelFileError(f"{source}: not {_article(kind)} {kind} file (format {found!r}, "
                             f"expected {format_name!r})")
    version = doc.get("version")
    if version not in versions:
        raise ModelFileError(f"{source}: {kind} format version {version!r} is not supported "
                             f"(this agora reads version {', '.join(map(str, versions))}); "
                             f"retrain it with `{retrain}`")
    return doc


def _article(noun: str) -> str:
    return "an" if noun[:1] in "aeiou" else "a"


def loads(data: bytes, *, source: str = "model") -> ObstacleModel:
    doc = open_document(data, source=source, kind="obstacle model", format_name=FORMAT,
                        versions=SUPPORTED_VERSIONS, retrain="agora vision train")
    try:
        grid = CellGrid(**doc["grid"])
        params = ClassifierParams(**doc["params"])
        arrays = {name: _array(name, doc["arrays"][name]) for name in _ARRAYS}
        return ObstacleModel(grid=grid, params=params, info=dict(doc.get("info") or {}), **arrays)
    except ModelFileError as exc:
        raise ModelFileError(f"{source}: {exc}") from exc
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: malformed obstacle model: {exc}") from exc

