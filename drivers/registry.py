"""Choosing a robot's driver by name (4.2.1): ``sim``, or a scheme another package provides.

A driver spec is ``SCHEME`` or ``SCHEME:ARGUMENT`` (``sim``; ``serial:/dev/ttyUSB0`` once such a driver
exists). The scheme names a factory, ``factory(bus, rid, argument) -> Driver``; agora has ``sim`` built in
and finds further schemes in installed packages' ``agora.drivers`` entry points (the entry point's name is
the scheme), as behaviours come from ``agora.behaviours``. A robot daemon takes its spec from
``agora agent robot --driver SPEC``, else the robot file's top-level ``driver`` key, else ``sim``.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from importlib import metadata
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from agora.agents.runtime.transport import Bus
    from agora.drivers.base import Driver

ENTRY_POINT_GROUP = "agora.drivers"
DEFAULT_SPEC = "sim"
DriverFactory = Callable[["Bus", str, str], "Driver"]
"""(bus, robot id, the spec's argument) -> a driver for that robot."""


class DriverSpecError(ValueError):
    """A driver spec that names no driver, or a driver that refuses its argument; one line."""


def _sim(bus: Bus, rid: str, argument: str) -> Driver:
    from agora.drivers.sim_driver import SimDriver

    return SimDriver(bus, rid)


BUILT_IN: dict[str, DriverFactory] = {"sim": _sim}
_NO_ARGUMENT = {"sim"}
"""Built-in schemes that take no argument."""


def installed() -> dict[str, metadata.EntryPoint]:
    """The schemes installed packages advertise (entry point name -> entry point), not loaded yet."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def known_schemes() -> list[str]:
    return sorted(set(BUILT_IN) | set(installed()))


def parse_spec(spec: str) -> tuple[str, str]:
    """(scheme, argument) of ``SCHEME[:ARGUMENT]``."""
    scheme, _, argument = spec.strip().partition(":")
    if not scheme:
        raise DriverSpecError(f"driver {spec!r}: expected SCHEME or SCHEME:ARGUMENT (e.g. sim)")
    return scheme, argument


def driver_factory(spec: str) -> tuple[DriverFactory, str]:
    """The factory and argument a spec names; DriverSpecError for an unknown scheme or a bad argument."""
    scheme, argument = parse_spec(spec)
    if scheme in BUILT_IN:
        if scheme in _NO_ARGUMENT and argument:
            raise DriverSpecError(f"driver {spec!r}: the {scheme} driver takes no argument")
        return BUILT_IN[scheme], argument
    entry_point = installed().get(scheme)
    if entry_point is None:
        raise DriverSpecError(f"unknown driver {scheme!r} in {spec!r}; known: {', '.join(known_schemes())} "
                              f"(other packages add drivers under the {ENTRY_POINT_GROUP!r} entry points)")
    try:
        factory = entry_point.load()
    except Exception as exc:  # noqa: BLE001 - another package's import error, reported in one line
        raise DriverSpecError(f"driver {scheme!r} ({entry_point.value}) cannot be loaded: {exc!r}") from None
    if not callable(factory):
        raise DriverSpecError(f"driver {scheme!r} ({entry_point.value}) is not a factory(bus, rid, argument)")
    return factory, argument


def robot_file_spec(robot_toml: str, *, source: str) -> str | None:
    """The robot file's top-level ``driver`` key, if it has one."""
    try:
        value = tomllib.loads(robot_toml).get("driver")
    except tomllib.TOMLDecodeError as exc:
        raise DriverSpecError(f"{source}: not valid TOML: {exc}") from None
    if value is not None and (not isinstance(value, str) or not value):
        raise DriverSpecError(f"{source}: driver must be a driver spec such as \"sim\", got {value!r}")
    return value


def choose_spec(flag: str | None, robot_toml: str, *, source: str) -> str:
    """``--driver`` if given, else the robot file's ``driver``, else ``sim``."""
    return flag or robot_file_spec(robot_toml, source=source) or DEFAULT_SPEC
