"""Drawing the OpenLock room: an RGB array (headless numpy rasteriser) and a text view.

The RGB image shows every lever in its colour (grey active, white inactive) on its track, the
arm's links and joints, the door with its black lock indicator (gone once unlocked) and the
green push button. World coordinates [-20, 20]^2 map onto a square image, y up.
"""

from __future__ import annotations

import numpy as np

from howwhy.sims.openlock.core import OPEN_BIT, RoomTables
from howwhy.sims.openlock.names import NUM_POSITIONS, POSITIONS
from howwhy.sims.openlock.physics import BUTTON, LEVER_TRAVEL, radial
from howwhy.sims.openlock.rooms import ACTIVE_COLOUR, INACTIVE_COLOUR, LEVER_POSES

EXTENT = 20.0
BACKGROUND = (0.97, 0.96, 0.92)
TRACK = (0.75, 0.72, 0.65)
OUTLINE = (0.2, 0.2, 0.2)
ARM = (0.15, 0.3, 0.6)
DOOR = (0.55, 0.35, 0.15)
LOCK = (0.0, 0.0, 0.0)
BUTTON_COLOUR = (0.1, 0.7, 0.2)


class _Canvas:
    def __init__(self, size: int):
        self.size = size
        self.image = np.empty((size, size, 3), dtype=np.float32)
        self.image[:] = BACKGROUND
        pixel = (np.arange(size) + 0.5) / size * 2 * EXTENT - EXTENT
        self.x, self.y = np.meshgrid(pixel, pixel[::-1])

    def segment(self, a, b, width: float, colour) -> None:
        a, b = np.asarray(a, float), np.asarray(b, float)
        d = b - a
        t = ((self.x - a[0]) * d[0] + (self.y - a[1]) * d[1]) / max(float(d @ d), 1e-12)
        t = t.clip(0.0, 1.0)
        dist2 = (self.x - a[0] - t * d[0]) ** 2 + (self.y - a[1] - t * d[1]) ** 2
        self.image[dist2 <= (width / 2) ** 2] = colour

    def circle(self, centre, radius: float, colour) -> None:
        mask = (self.x - centre[0]) ** 2 + (self.y - centre[1]) ** 2 <= radius**2
        self.image[mask] = colour


def render_rgb(tables: RoomTables, scene: dict, size: int = 256) -> np.ndarray:
    """Draw a scene as an RGB image.

    Parameters
    ----------
    tables : RoomTables
        The room (its active levers are drawn grey, the others white).
    scene : dict
        Lever, arm, door and lock positions (`PhysicsWorld.scene` or `resting_scene`).
    size : int
        The image's side, in pixels.

    Returns
    -------
    numpy.ndarray
        (size, size, 3) uint8.
    """
    canvas = _Canvas(size)
    for position in range(NUM_POSITIONS):
        start = np.array(LEVER_POSES[position][:2])
        canvas.segment(start, start + radial(position) * LEVER_TRAVEL, 0.4, TRACK)
    for position, centre in enumerate(scene["levers"]):
        angle = LEVER_POSES[position][2]
        half = 2.0 * np.array([np.cos(angle), np.sin(angle)])
        colour = ACTIVE_COLOUR if tables.room.active[position] else INACTIVE_COLOUR
        canvas.segment(np.subtract(centre, half), np.add(centre, half), 1.3, OUTLINE)
        canvas.segment(np.subtract(centre, half), np.add(centre, half), 1.0, colour)
    hinge, tip = scene["door"]
    canvas.segment(hinge, tip, 1.0, DOOR)
    if scene["door_locked"]:
        canvas.circle(tip, 0.9, LOCK)
    canvas.circle(BUTTON, 0.8, BUTTON_COLOUR)
    points = scene["arm"]
    for a, b in zip(points[:-1], points[1:], strict=True):
        canvas.segment(a, b, 0.8, ARM)
    for point in points:
        canvas.circle(point, 0.55, OUTLINE)
    return (canvas.image * 255).round().astype(np.uint8)


def describe_state(tables: RoomTables, state: int) -> str:
    """Describe an FSM state as text: one line per lever, then the door.

    Parameters
    ----------
    tables : RoomTables
        The room.
    state : int
        The FSM state (bit i: lever i pushed; bit 7: door open).

    Returns
    -------
    str
        The lines, joined.
    """
    lines = []
    for position, name in enumerate(POSITIONS):
        colour = "grey " if tables.room.active[position] else "white"
        pushed = "pushed" if state >> position & 1 else "pulled"
        lines.append(f"  {position} {name:<10s} {colour} {pushed}")
    door = "open" if state & OPEN_BIT else "closed"
    lock = "unlocked" if tables.door_unlocked[state] else "locked"
    lines.append(f"  door: {lock}, {door}")
    return "\n".join(lines)
