"""The wire codec: every message round-trips, every malformed payload is refused by field."""

from __future__ import annotations

import dataclasses
import importlib
import math
import types
import typing
from typing import Any, Union, get_args, get_origin, get_type_hints

import msgpack
import numpy as np
import pytest

from agora import schemas
from agora.schemas import checks
from agora.schemas import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, SchemaError, decode, encode
from agora.schemas.common import Ack, PoseData
from agora.schemas.compute import ProfitRequest
from agora.schemas.mapping import LocalMapSubmission, MapPatch, ScanRecord, SyncStatus
from agora.schemas.robot import FootprintScan, RobotState
from agora.schemas.sim import WorldTruth

MODULES = ["agora.schemas.common", "agora.schemas.robot", "agora.schemas.mapping", "agora.schemas.compute",
           "agora.schemas.sim", "agora.schemas.coalition", "agora.schemas.ops"]


# ---------------------------------------------------------------- helpers


def sample_value(hint: Any, meta: dict[str, Any]) -> Any:
    """A valid value for a field, chosen from its annotation and its spec constraints."""
    origin = get_origin(hint)
    if origin in (Union, types.UnionType):
        return sample_value(next(a for a in get_args(hint) if a is not type(None)), meta)
    if origin is typing.Literal:
        return get_args(hint)[0]
    if dataclasses.is_dataclass(hint):
        return sample_message(hint)
    if hint is np.ndarray:
        return sample_array(meta)
    if origin in (tuple, list, dict):
        return sample_container(origin, get_args(hint), meta)
    if hint in (int, float):
        return sample_number(hint, meta)
    scalars = {bool: True, str: "s", bytes: b"\x00\x01\xff"}
    if hint in scalars:
        return scalars[hint]
    raise AssertionError(f"no sample for {hint!r}")


def sample_array(meta: dict[str, Any]) -> np.ndarray:
    dtype = np.dtype(meta.get("dtype") or "<f8")
    shape = tuple(3 if s is None else s for s in (meta.get("shape") or (2,)))
    if meta.get("check") is checks.covariance:  # a covariance must be symmetric PSD
        return np.broadcast_to(np.array([[0.25, 0.125], [0.125, 0.5]]), shape).astype(dtype)
    values = np.arange(math.prod(shape)).reshape(shape)
    if dtype.kind == "b":
        return values % 2 == 1
    return (values % 200 + 0.25 * (dtype.kind == "f")).astype(dtype)


def sample_container(origin: type, args: tuple[Any, ...], meta: dict[str, Any]) -> Any:
    if origin is tuple:
        if args and args[-1] is Ellipsis:
            return (sample_value(args[0], meta),) * 2
        return tuple(sample_value(a, meta) for a in args)
    if origin is list:
        return [sample_value(args[0], meta)] * 2
    key_hint, value_hint = args
    key = 7 if key_hint is int else "k"
    return {key: sample_value(value_hint, meta)}


def sample_number(hint: type, meta: dict[str, Any]) -> int | float:
    value = hint(3) if hint is int else 0.625
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None:
        value = max(value, hint(lo))
    if hi is not None:
        value = min(value, hint(hi))
    return value


def sample_message(cls: type) -> Any:
    """One instance of cls with every field filled, including those that have defaults."""
    hints = get_type_hints(cls)
    return cls(**{f.name: sample_value(hints[f.name], dict(f.metadata)) for f in dataclasses.fields(cls)})


def assert_same(a: Any, b: Any, path: str = "msg") -> None:
    """Deep equality that also requires identical types, dtypes and shapes."""
    assert type(a) is type(b), f"{path}: {type(a).__name__} became {type(b).__name__}"
    if isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), f"{path}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert [(type(k), k) for k in a] == [(type(k), k) for k in b], f"{path}: keys differ"
        for k in a:
            assert_same(a[k], b[k], f"{path}[{k!r}]")
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def tamper(msg: Any, mutate: typing.Callable[[dict[str, Any]], None]) -> bytes:
    """Encode msg, let mutate edit the raw envelope, and pack it again."""
    envelope = msgpack.unpackb(encode(msg), raw=False, strict_map_key=False)  # arrays stay ExtType
    mutate(envelope)
    return msgpack.packb(envelope, use_bin_type=True)


def refused(data: bytes, expected: type | None = None) -> SchemaError:
    with pytest.raises(SchemaError) as info:
        decode(data, expected)
    return info.value


def pose(x_m: float = 1.25, y_m: float = -0.5, theta_rad: float = 0.75) -> PoseData:
    return PoseData(x_m=x_m, y_m=y_m, theta_rad=theta_rad)


def robot_state(**changes: Any) -> RobotState:
    fields = dict(rid="r1", tick=12, pose=pose(), cov_xy_m2=np.array([[4e-4, 1e-5], [1e-5, 9e-4]]),
                  error_cells2=3.5, behaviour="LOCAL_AREA_EXPLORATION")
    return RobotState(**(fields | changes))


# ---------------------------------------------------------------- round trips


def test_every_dataclass_in_the_message_modules_is_registered():
    registry = schemas.registered()
    for name in MODULES:
        module = importlib.import_module(name)
        classes = [c for c in vars(module).values()
                   if isinstance(c, type) and dataclasses.is_dataclass(c) and c.__module__ == name]
        assert classes, name
        for cls in classes:
            assert registry.get(cls.__name__) is cls, f"{name}.{cls.__name__} cannot be sent"


@pytest.mark.parametrize("name", sorted(schemas.registered()))
def test_every_message_type_round_trips(name):
    cls = schemas.registered()[name]
    msg = sample_message(cls)
    again = decode(encode(msg), expected=cls)
    assert_same(msg, again)


def test_arrays_keep_dtype_shape_values_and_are_writable():
    cov = np.array([[4e-4, 1.5e-5], [1.5e-5, 9e-4]], dtype="<f8")
    again = decode(encode(robot_state(cov_xy_m2=cov)), expected=RobotState)
    assert again.cov_xy_m2.dtype == np.float64 and again.cov_xy_m2.shape == (2, 2)
    assert again.cov_xy_m2.tolist() == cov.tolist()  # bit-exact, not approximately
    grid = np.arange(12, dtype=np.uint8).reshape(3, 4)
    patch = decode(encode(MapPatch(ix0=0, iy0=0, cells=grid.T)), expected=MapPatch)  # a non-contiguous view
    assert patch.cells.shape == (4, 3) and patch.cells.tolist() == grid.T.tolist()
    patch.cells[0, 0] = 200  # robots draw into what they fetched
    assert patch.cells[0, 0] == 200


def test_empty_arrays_round_trip():
    scan = FootprintScan(rid="r1", tick=0, scan_id=0, points_robot_m=np.zeros((0, 2), dtype=np.float32),
                         occupied=np.zeros(0, dtype=bool))
    again = decode(encode(scan), expected=FootprintScan)
    assert again.points_robot_m.shape == (0, 2) and again.points_robot_m.dtype == np.float32
    assert again.occupied.shape == (0,) and again.occupied.dtype == np.bool_


def test_int_keys_tuples_and_optionals_keep_their_types():
    truth = WorldTruth(occupied=np.array([[True, False], [False, True]]), cell_m=0.02,
                       poses={"r1": pose()}, scan_poses={0: pose(0.0, 0.0, 0.0), 41: pose()}, moves={"r1": 9})
    again = decode(encode(truth), expected=WorldTruth)
    assert list(again.scan_poses) == [0, 41] and again.scan_poses[41] == pose()
    assert again.occupied.tolist() == [[True, False], [False, True]]

    request = dataclasses.replace(sample_message(ProfitRequest), geometry=(504, 84, 28, 14, 0.02))
    again = decode(encode(request), expected=ProfitRequest)
    assert again.geometry == (504, 84, 28, 14, 0.02)
    assert type(again.geometry) is tuple and [type(v) for v in again.geometry] == [int, int, int, int, float]
    assert all(type(p) is tuple for p in again.others_m)

    status = decode(encode(SyncStatus(stale=True, bbox=(1, 2, 30, 40))), expected=SyncStatus)
    assert status.bbox == (1, 2, 30, 40) and type(status.bbox) is tuple
    assert decode(encode(SyncStatus(stale=False)), expected=SyncStatus).bbox is None
    state = decode(encode(robot_state(target=(0.5, 1.5))), expected=RobotState)
    assert state.target == (0.5, 1.5) and type(state.target) is tuple and state.coalition is None


def test_arrays_travel_as_raw_bytes():
    cells = (128 + np.arange(84 * 84) % 127).astype(np.uint8).reshape(84, 84)  # free cells, all >= 128
    data = encode(MapPatch(ix0=28, iy0=56, cells=cells))
    assert cells.tobytes() in data
    # As a msgpack list every value >= 128 would take 2 bytes: more than 14 KB.
    assert 84 * 84 < len(data) < 84 * 84 + 128


def test_float_fields_accept_ints_and_return_floats():
    data = tamper(pose(), lambda env: env["d"].update(x_m=2))
    again = decode(data, expected=PoseData)
    assert again.x_m == 2.0 and type(again.x_m) is float


def test_defaulted_fields_may_be_left_out():
    data = tamper(robot_state(battery=0.5), lambda env: env["d"].pop("battery"))
    assert decode(data, expected=RobotState).battery == 1.0


# ---------------------------------------------------------------- refusals


@pytest.mark.parametrize("data", [b"", b"\xc1", b"not msgpack at all", encode(pose())[:-3],
                                  msgpack.packb([1, 2, 3]), msgpack.packb({"v": 1, "t": "PoseData"})],
                         ids=["empty", "reserved-byte", "text", "truncated", "list", "no-body"])
def test_garbage_is_refused_as_payload(data):
    assert refused(data).field == "payload"


def test_non_bytes_are_refused():
    assert refused("PoseData").field == "payload"  # type: ignore[arg-type]


def test_wrong_schema_version_is_refused():
    error = refused(tamper(pose(), lambda env: env.update(v=SCHEMA_VERSION + 1)))
    assert error.field == "v" and str(SCHEMA_VERSION + 1) in error.message


@pytest.mark.parametrize("name", ["NoSuchMessage", 7, None])
def test_unknown_type_is_refused(name):
    assert refused(tamper(pose(), lambda env: env.update(t=name))).field == "t"


def test_expected_type_refuses_another_message():
    data = encode(pose())
    error = refused(data, expected=RobotState)
    assert error.field == "t" and "RobotState" in error.message and "PoseData" in error.message
    assert decode(data, expected=PoseData) == pose()


def _set(path: str, value: Any) -> typing.Callable[[dict[str, Any]], None]:
    """A mutation setting env['d'] at a dotted path (list items as ints)."""
    def mutate(env: dict[str, Any]) -> None:
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        node = env["d"]
        for p in parents:
            node = node[p]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value
    return mutate


_DELETE = object()
F4_COV = msgpack.ExtType(1, msgpack.packb(["<f4", [2, 2]]) + np.eye(2, dtype="<f4").tobytes())
F8_3X3 = msgpack.ExtType(1, msgpack.packb(["<f8", [3, 3]]) + np.eye(3).tobytes())
NAN_COV = msgpack.ExtType(1, msgpack.packb(["<f8", [2, 2]]) + np.array([[1.0, np.nan], [0, 1]]).tobytes())
BIG_ENDIAN_COV = msgpack.ExtType(1, msgpack.packb([">f8", [2, 2]]) + np.eye(2, dtype=">f8").tobytes())


@pytest.mark.parametrize(("path", "value", "field"), [
    ("pose.theta_rad", _DELETE, "pose.theta_rad"),          # missing, nested
    ("rid", _DELETE, "rid"),                                # missing, top level
    ("tick", "12", "tick"),                                 # wrong type
    ("tick", True, "tick"),                                 # a bool is not an int
    ("tick", 1.5, "tick"),
    ("pose", "here", "pose"),
    ("pose", None, "pose"),                                 # null where not optional
    ("pose.x_m", "1.0", "pose.x_m"),
    ("stopped", 1, "stopped"),
    ("target", [0.5], "target"),                            # tuple of the wrong length
    ("target", [0.5, "x"], "target"),
    ("pose.x_m", math.nan, "pose.x_m"),                     # non-finite floats
    ("error_cells2", math.inf, "error_cells2"),
    ("revenue", -math.inf, "revenue"),
    ("battery", 2.0, "battery"),                            # out of range
    ("battery", -0.1, "battery"),
    ("pose.theta_rad", 7.5, "pose.theta_rad"),
    ("tick", -1, "tick"),
    ("error_cells2", -1e-9, "error_cells2"),
    ("cov_xy_m2", F4_COV, "cov_xy_m2"),                     # wrong dtype
    ("cov_xy_m2", BIG_ENDIAN_COV, "cov_xy_m2"),
    ("cov_xy_m2", F8_3X3, "cov_xy_m2"),                     # wrong shape
    ("cov_xy_m2", NAN_COV, "cov_xy_m2"),                    # NaN inside an array
    ("cov_xy_m2", [[1.0, 0.0], [0.0, 1.0]], "cov_xy_m2"),   # a list is not an array
    ("pose.z_m", 0.0, "pose.z_m"),                          # unknown field, nested
    ("colour", "red", "colour"),                            # unknown field, top level
])
def test_bad_robot_state_is_refused_naming_the_field(path, value, field):
    error = refused(tamper(robot_state(), _set(path, value)), expected=RobotState)
    assert error.field == field, error


def test_unknown_field_keys_of_mixed_types_are_still_a_schema_error():
    # A hostile peer can send int and str keys together; sorting them must not crash the codec.
    error = refused(tamper(Ack(), lambda env: env["d"].update({1: 0, "extra": 0})))
    assert error.field in {"1", "extra"}


@pytest.mark.parametrize(("path", "value", "field"), [
    ("scans.1.error_cells2", -1.0, "scans[1].error_cells2"),
    ("scans.0.pose.theta_rad", math.nan, "scans[0].pose.theta_rad"),
    ("scans", "none", "scans"),
    ("index", [1, 2, 3], "index"),
    ("index", [1, "2"], "index[1]"),
    ("cells_rle", "text", "cells_rle"),
    ("seq", -1, "seq"),
])
def test_bad_submission_is_refused_naming_the_field(path, value, field):
    sub = LocalMapSubmission(rid="r1", seq=3, index=(1, 2), cells_rle=b"\xff\x7f",
                             scans=[ScanRecord(scan_id=5, pose=pose(), error_cells2=1.0)] * 2)
    assert refused(tamper(sub, _set(path, value)), expected=LocalMapSubmission).field == field


def test_bad_dict_entries_are_refused_naming_the_entry():
    truth = WorldTruth(occupied=np.zeros((2, 2), dtype=bool), cell_m=0.02, poses={"r1": pose()},
                       scan_poses={3: pose()}, moves={"r1": 1})

    def str_key(env: dict[str, Any]) -> None:
        env["d"]["scan_poses"] = {"3": env["d"]["scan_poses"][3]}

    assert refused(tamper(truth, str_key)).field == "scan_poses.key"
    assert refused(tamper(truth, lambda env: env["d"]["scan_poses"][3].update(theta_rad=9.0))).field \
        == "scan_poses[3].theta_rad"


def test_malformed_array_bodies_are_schema_errors():
    short = msgpack.ExtType(1, msgpack.packb(["<f8", [2, 2]]) + bytes(8 * 3))
    objects = msgpack.ExtType(1, msgpack.packb(["|O", [1]]) + bytes(8))
    bad_dtype = msgpack.ExtType(1, msgpack.packb(["no-such-dtype", [1]]) + bytes(8))
    for ext in (short, objects, bad_dtype):
        refused(tamper(robot_state(), _set("cov_xy_m2", ext)), expected=RobotState)


def _submission_of_size(total_bytes: int) -> bytes:
    """A well-formed LocalMapSubmission envelope of exactly total_bytes, packed without encode's check."""
    def pack(n: int) -> bytes:
        body = {"rid": "r1", "seq": 0, "index": [0, 0], "cells_rle": b"\x01" * n, "scans": [], "updated": False,
                "incarnation": 0}
        return msgpack.packb({"v": SCHEMA_VERSION, "t": "LocalMapSubmission", "d": body}, use_bin_type=True)

    overhead = len(pack(1 << 17)) - (1 << 17)  # bin32 header from here up
    data = pack(total_bytes - overhead)
    assert len(data) == total_bytes
    return data


def test_payload_size_limit():
    at_limit = _submission_of_size(MAX_PAYLOAD_BYTES)
    sub = decode(at_limit, expected=LocalMapSubmission)
    assert len(encode(sub)) == MAX_PAYLOAD_BYTES

    over = _submission_of_size(MAX_PAYLOAD_BYTES + 1)
    error = refused(over)
    assert error.field == "payload" and str(MAX_PAYLOAD_BYTES) in error.message
    bigger = dataclasses.replace(sub, cells_rle=sub.cells_rle + b"\x01")
    with pytest.raises(SchemaError, match="exceeds"):
        encode(bigger)


def test_encode_refuses_unregistered_objects():
    @dataclasses.dataclass(frozen=True)
    class PoseData:  # same name as a registered message, but not that class
        x_m: float = 0.0

    for obj in (PoseData(), {"x_m": 1.0}, "PoseData", None):
        with pytest.raises(TypeError, match="not a registered message"):
            encode(obj)
