"""Fixed parameters of the agent and the world, in one place (see DESIGN.md).

Units are metres and degrees here (user-facing); code converts to radians where it needs them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class AgentParams:
    """The embodied agent: body, camera and action set."""

    radius: float = 0.15
    """Collision radius of the agent's body (m)."""
    camera_height: float = 1.0
    """Height of the camera above the floor (m)."""
    vfov_deg: float = 60.0
    """Vertical field of view of the camera (degrees)."""
    forward_step: float = 0.25
    """Distance of one forward action (m)."""
    turn_deg: float = 9.0
    """Angle of one turn action (degrees); 360 / turn_deg headings."""
    max_actions: int = 100
    """Episode length limit in actions."""


@dataclass(frozen=True)
class WorldParams:
    """Houses and the occupancy grid."""

    wall_height: float = 2.7
    """Height of walls and ceiling (m)."""
    wall_thickness: float = 0.1
    """Thickness of walls (m), centred on the room boundaries."""
    door_height: float = 2.1
    """Height of door gaps (m); a lintel fills the wall above."""
    railing_height: float = 1.0
    """Height of balcony walls that face the outside (m)."""
    grid_cell: float = 0.1
    """Occupancy grid cell size (m)."""


AGENT = AgentParams()
WORLD = WorldParams()
