"""The robot actor (2.2, 4.2, 5.2) and the components it is built from.

``from agora.agents.robot import RobotActor, RobotConfig`` is the way in; the
modules of this package are the parts the actor holds.
"""

from agora.agents.robot.actor import RobotActor
from agora.agents.robot.config import RobotConfig

__all__ = ["RobotActor", "RobotConfig"]
