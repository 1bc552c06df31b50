"""``agora map save OUT.yaml``: the running deployment's global map, saved as map_server files.

Asks the Map Aggregator of ``--mission`` (through the local router unless
``--connect``/``--config`` say otherwise) for its size and then its committed
cells, a band of rows at a time, and writes ``OUT.yaml`` + ``OUT.pgm``
(``agora.deploy.map_export``): what ROS tools and ``agora run --floor`` read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from agora.deploy.cli_args import plain

if TYPE_CHECKING:
    from agora.agents.runtime.bus import Bus

BAND_ROWS = 256
"""Rows asked for at once: a 1512-cell-wide map is 390 KB a band, well under a message's limit."""


def add_map_parser(sub: argparse._SubParsersAction, formatter: type[argparse.HelpFormatter]) -> None:
    from agora.agents.runtime.zenoh_config import add_zenoh_args

    p = sub.add_parser("map", help="save a running deployment's map as map_server files (map.yaml + map.pgm)",
                       description=plain(__doc__), formatter_class=formatter)
    actions = p.add_subparsers(dest="map_command", required=True)
    save = actions.add_parser("save", help="ask the aggregator for its map and write OUT.yaml + OUT.pgm",
                              formatter_class=formatter)
    save.add_argument("out", type=Path, help="the YAML to write (the image goes beside it, as OUT.pgm)")
    save.add_argument("--mission", default="sim", help="mission name (key prefix agora/{mission})")
    save.add_argument("--origin", type=float, nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                      help="map-frame position of the map's lower-left corner [m] (the floor's ROS origin)")
    save.add_argument("--timeout", type=float, default=10.0, metavar="S", help="seconds to wait for each answer")
    add_zenoh_args(save)


async def fetch_map(bus: Bus, *, timeout_s: float) -> tuple[np.ndarray, float]:
    """The aggregator's committed cells ``[iy, ix]`` and its cell size [m]."""
    from agora.agents.runtime import keys
    from agora.schemas.common import Ack
    from agora.schemas.mapping import MapAreaRequest, MapPatch, MapSummary

    summary = await bus.ask(keys.MAP_SUMMARY, Ack(), expected=MapSummary, timeout_s=timeout_s)
    side = summary.env_cells
    if side <= 0 or summary.cell_m <= 0:
        raise ValueError("the aggregator does not say its map's size (an older agora?)")
    bands = []
    for iy0 in range(0, side, BAND_ROWS):
        request = MapAreaRequest(ix0=0, iy0=iy0, ix1=side, iy1=min(side, iy0 + BAND_ROWS))
        patch = await bus.ask(keys.MAP_AREA, request, expected=MapPatch, timeout_s=timeout_s)
        bands.append(np.asarray(patch.cells, dtype=np.uint8))
    return np.concatenate(bands, axis=0), summary.cell_m


async def run_map(args: argparse.Namespace) -> int:
    from agora.agents.runtime.bus import BusError
    from agora.deploy.map_export import write_map_server
    from agora.deploy.status import open_mesh

    if args.out.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"map save: OUT must end in .yaml, got {args.out.name}")
    bus = open_mesh(args, "map save")
    if bus is None:
        return 1
    try:
        cells, cell_m = await fetch_map(bus, timeout_s=args.timeout)
    except BusError as exc:
        print(f"agora map save: the map aggregator of mission {args.mission!r} did not answer: {exc}",
              file=sys.stderr)
        return 1
    finally:
        bus.close()
    yaml_path, image_path = write_map_server(args.out, cells, cell_m=cell_m, origin_m=tuple(args.origin))
    known = float(np.mean(cells != 127))
    print(f"wrote {yaml_path} and {image_path}: {cells.shape[1]} x {cells.shape[0]} cells of {cell_m:g} m, "
          f"{known:.1%} known")
    return 0
