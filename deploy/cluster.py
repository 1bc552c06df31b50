"""A campaign's missions on a Dask cluster: ``agora sweep CAMPAIGN.toml --cluster ADDRESS``.

Each mission is one task. It runs whole inside one worker process, as it does
locally (its own embedded Zenoh router on that host's loopback), in a scratch
folder of its own: the files it needs (robot file, models, a floor plan) travel
with the task as bytes, and what it wrote (``metrics.json``, the maps, the
journal) travels back to the mission's folder under ``--out``. Nothing assumes
a shared file system. The worker hosts need agora installed (``pip install
'agora[cluster]'``); ``dask worker ADDRESS --nthreads 1`` runs one mission at
a time on a host, as ``--processes`` does locally.

A task whose worker dies is run again on another one (the scheduler's
``allowed-failures``, bounded); a mission that raises is tried ``RETRIES``
more times and then reported failed, and the campaign goes on without it.
``local:N`` starts a local cluster of N worker processes for this sweep alone.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from agora.deploy.mission_config import FILE_FIELDS, MissionConfig
from agora.sim.ros_map import read_map_yaml

RETRIES = 2
"""Further tries of a mission that raised, before it is reported failed."""
Progress = Callable[[int, int, MissionConfig, dict[str, Any]], None]


@dataclasses.dataclass(frozen=True)
class ShippedMission:
    """A mission as it travels to a worker: its configuration and the bytes of every file it names."""

    config: MissionConfig
    files: dict[str, tuple[str, bytes]]
    """field → (file name, content) for the file fields and a floor given as a file."""
    extra: dict[str, bytes]
    """Files the shipped ones refer to by name (a map_server YAML's image), by name."""


def ship(cfg: MissionConfig) -> ShippedMission:
    """``cfg`` with the files it names read into the task."""
    files: dict[str, tuple[str, bytes]] = {}
    extra: dict[str, bytes] = {}
    for field in FILE_FIELDS:
        value = getattr(cfg, field)
        if value:
            files[field] = (Path(value).name, Path(value).read_bytes())
    floor = Path(cfg.floor) if cfg.floor else None
    if floor is not None and floor.is_file():
        files["floor"] = (floor.name, floor.read_bytes())
        if floor.suffix.lower() in (".yaml", ".yml"):  # a map_server YAML: its image goes too
            image = read_map_yaml(floor).image
            extra[image.name] = image.read_bytes()
        elif floor.with_suffix(".yaml").exists():  # an image: the YAML of its stem beside it goes too
            extra[floor.with_suffix(".yaml").name] = floor.with_suffix(".yaml").read_bytes()
    return ShippedMission(config=cfg, files=files, extra=extra)


def run_shipped(mission: ShippedMission) -> dict[str, Any]:
    """On a worker: unpack the files into a scratch folder, run the mission there, return its report and the
    files it wrote (name → bytes). Raises what the mission raises (the scheduler retries it)."""
    from agora.deploy.mission import run_mission

    scratch = Path(tempfile.mkdtemp(prefix="agora-mission-"))
    try:
        changes: dict[str, Any] = {"out": scratch / "out"}
        for field, (name, content) in mission.files.items():
            (scratch / name).write_bytes(content)
            changes[field] = str(scratch / name) if field == "floor" else scratch / name
        for name, content in mission.extra.items():
            (scratch / name).write_bytes(content)
        floor = scratch / mission.files["floor"][0] if "floor" in mission.files else None
        if floor is not None and floor.suffix.lower() in (".yaml", ".yml"):
            _image_beside(floor)
        local = dataclasses.replace(mission.config, **changes)
        result = asyncio.run(run_mission(local))
        written = {p.name: p.read_bytes() for p in local.out.iterdir() if p.is_file()}
        return {"report": result.report, "files": written}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _image_beside(yaml: Path) -> None:
    """A shipped map_server YAML names its image by its bare name: the image was shipped beside it."""
    lines = yaml.read_text(encoding="utf-8").splitlines()
    for i, line in enumerate(lines):
        if line.split("#", 1)[0].strip().startswith("image:"):
            named = line.split(":", 1)[1].strip().strip("'\"")
            lines[i] = f"image: {Path(named).name}"
    yaml.write_text("\n".join(lines) + "\n", encoding="utf-8")


def land(cfg: MissionConfig, result: dict[str, Any]) -> dict[str, Any]:
    """Write what a worker sent back into ``cfg.out``; the report names the submitting machine's files."""
    report = dict(result["report"])
    report["config"] = cfg.as_dict()  # the worker's scratch paths mean nothing here; the digests still hold
    cfg.out.mkdir(parents=True, exist_ok=True)
    for name, content in result["files"].items():
        (cfg.out / name).write_bytes(content)
    (cfg.out / "metrics.json").write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report


def open_client(address: str) -> tuple[Any, Any]:
    """A Dask client for ``address`` (``local:N``: a local cluster of N processes, closed with the client)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError("--cluster needs Dask's distributed: pip install 'agora[cluster]'") from None
    if address.startswith("local:"):
        try:
            n = int(address.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"--cluster local:N needs a number of processes of at least 1, got {address!r}")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        return Client(cluster), cluster
    try:
        return Client(address, timeout=10), None
    except OSError as exc:
        raise ValueError(f"--cluster {address}: no Dask scheduler answers ({exc})") from None


def run_missions(configs: list[MissionConfig], *, address: str, progress: Progress | None = None,
                 keep_going: bool = True, retries: int = RETRIES) -> Iterator[tuple[int, dict[str, Any]]]:
    """Yield (index, report) as the cluster finishes missions; on Ctrl-C (or when the caller stops early) the
    campaign's tasks are cancelled on the cluster."""
    from distributed import as_completed

    client, cluster = open_client(address)
    try:
        futures = {client.submit(run_shipped, ship(cfg), key=f"agora-mission-{i}-{cfg.seed}", pure=False,
                                 retries=retries): i for i, cfg in enumerate(configs)}
        try:
            for done, future in enumerate(as_completed(futures), start=1):
                i = futures[future]
                try:
                    report = land(configs[i], future.result())
                except Exception as exc:  # noqa: BLE001 - a mission that failed on every try is reported
                    if not keep_going:
                        raise
                    report = {"error": f"{type(exc).__name__}: {exc}"}
                if progress:
                    progress(done, len(configs), configs[i], report)
                yield i, report
        except BaseException:
            client.cancel(list(futures), force=True)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
