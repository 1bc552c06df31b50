"""Write the ProfitRequest fixture the same-answers test replays (issue 28, point 7).

Runs fixed-seed missions (routes over local maps and over terrain), keeps the
requests the robots evaluated, picks an evenly spread subset of each
profit-centric behaviour and writes them, encoded with the wire codec and
zlib-compressed, to tests/robot_core/data/profit_requests.msgpack.zlib.

    .venv/bin/python bench/capture_fixture.py
"""

from __future__ import annotations

import asyncio
import tempfile
import zlib
from pathlib import Path

import msgpack
from captured_requests import captured_requests

from agora.deploy.mission import MissionConfig
from agora.schemas.codec import encode

FIXTURE = Path(__file__).resolve().parent.parent / "tests" / "robot_core" / "data" / "profit_requests.msgpack.zlib"
PER_BEHAVIOUR = 30
"""Requests kept per behaviour and mission."""
MISSIONS = [
    {"robots": 4, "steps": 100, "seed": 3, "routes": "local-maps"},
    {"robots": 2, "steps": 80, "seed": 4, "routes": "terrain"},
]


def spread(items: list, count: int) -> list:
    """``count`` items evenly spread over the list, first and last included."""
    if len(items) <= count:
        return items
    return [items[round(k * (len(items) - 1) / (count - 1))] for k in range(count)]


async def main() -> None:
    kept = []
    with tempfile.TemporaryDirectory() as tmp:
        for n, settings in enumerate(MISSIONS):
            captured = await captured_requests(MissionConfig(workers=0, record=False, out=Path(tmp) / str(n),
                                                             **settings))
            for name in ("LOCAL_AREA_EXPLORATION", "WIDE_AREA_EXPLORATION"):
                chosen = spread([r for r in captured if r.behaviour == name], PER_BEHAVIOUR)
                kept += chosen
                print(f"mission {n} ({settings}): {len(chosen)} {name} requests")
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    FIXTURE.write_bytes(zlib.compress(msgpack.packb([encode(r) for r in kept], use_bin_type=True), 9))
    print(f"wrote {len(kept)} requests, {FIXTURE.stat().st_size} bytes, to {FIXTURE}")


if __name__ == "__main__":
    asyncio.run(main())
