"""Classification accuracy of a ``--sensor camera`` mission against ground truth (thesis 4.2.3, fig. 4.7).

Scored outside the robots, which never see the truth: each robot publishes
(and keeps) the class it gave every cell of every frame, with the frame's scan
id; the world used by ``agora run`` remembers, per scan id, the true pose of the
capture, the other robots' true poses and the tick. After the mission the
frame's labels are rendered again from that view (labels do not depend on the
pixel noise or the light, only on the geometry), each cell's truth is the
majority of its pixels (confident when >= 80 % agree), and the six outcomes of
fig. 4.7 are counted. Rendering costs a few ms, so at most ``max_frames``
frames, evenly spread over the mission, are scored.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from agora.deploy.vision import Outcomes
from agora.deploy.vision_data import truth_of_frame
from agora.robot_core.geometry import Pose
from agora.robot_core.vision.features import CellGrid
from agora.schemas.sim import CaptureReply
from agora.schemas.vision import CellClasses
from agora.sim.camera import render_frame
from agora.sim.world import WorldState


@dataclass
class View:
    pose: Pose
    others: dict[str, Pose]
    tick: int


@dataclass
class ScoredWorld(WorldState):
    """The world of a camera mission, remembering the view of every frame it rendered."""

    views: dict[int, View] = field(default_factory=dict)

    def capture(self, rid: str, tick: int) -> CaptureReply:
        others = {other: r.pose for other, r in self.robots.items() if other != rid}
        pose = self.robots[rid].pose
        reply = super().capture(rid, tick)
        if reply.frame is not None:
            self.views[reply.frame.scan_id] = View(pose=pose, others=others, tick=tick)
        return reply


def score_frames(world: ScoredWorld, classified: Iterable[CellClasses], *,
                 max_frames: int = 300) -> tuple[Outcomes, int]:
    """Fig. 4.7's counts over (at most ``max_frames`` of) the robots' classified frames; and the frames scored."""
    if world.scene is None or world.camera is None:
        raise ValueError("only a camera world's frames can be scored")
    items = sorted((c for c in classified if c.scan_id in world.views), key=lambda c: c.scan_id)
    if len(items) > max_frames:
        items = [items[i] for i in np.linspace(0, len(items) - 1, max_frames).round().astype(int)]
    grid = CellGrid(width_px=world.camera.width_px, height_px=world.camera.height_px)
    outcomes = Outcomes.empty()
    rng = np.random.default_rng(0)  # pixel noise only; the labels do not depend on it
    for cells in items:
        view = world.views[cells.scan_id]
        frame = render_frame(world.scene, view.pose, camera=world.camera, tick=view.tick, rng=rng,
                             robots=view.others)
        truth, confident = truth_of_frame(frame.labels, grid)
        if truth.shape != cells.classes.shape:
            raise ValueError(f"scan {cells.scan_id}: {cells.classes.shape} cell classes for a {truth.shape} grid")
        outcomes.add(truth, confident, cells.classes)
    return outcomes, len(items)
