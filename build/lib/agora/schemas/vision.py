"""What a robot's obstacle classifier publishes (thesis 4.2.3)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agora.schemas.codec import message, spec


@message
@dataclass(frozen=True)
class CellClasses:
    """The class the robot gave each 9 x 6-pixel cell of one camera frame (published on
    ``robots/{rid}/sensors/cells``, so accuracy can be scored outside the robot)."""

    rid: str = spec("robot id")
    tick: int = spec("tick", lo=0)
    scan_id: int = spec("scan id of the frame (and of the scan made from it)", lo=0)
    classes: np.ndarray = spec("(rows, cols) 0 free, 1 obstacle, 2 not classified; row 0 at the top",
                               dtype="|u1", shape=(None, None))
