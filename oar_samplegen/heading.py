"""Which way a scan's frame faces in its room: the heading of the scanner when the capture started.

A 3RScan frame is gravity aligned with an arbitrary yaw, but not an arbitrary yaw *of the room*: the people who
scanned a room again started in similar poses. In the real 3RScan.json (478 environments, 903 rescans) the
rescan -> reference yaw is within 45° of 0° for 42.6 % of the rescans (25 % if headings were independent), near
90° / 180° / 270° for 22.0 / 14.7 / 20.6 %, while folded to the nearest multiple of 90° it is almost uniform
(38 / 30 / 32 % at 0-15 / 15-30 / 30-45°): scans start at a room-bound heading, but not aligned to the walls.

The model here: a scan starts at the room's entrance, looking into the room, with probability ENTRANCE_P and a
spread of ENTRANCE_SPREAD_DEG about the door's inward normal; otherwise at any heading. The two values are the
best fit of that model to the real rescan yaws above (relative yaw of two independent draws: 42 / 21 / 15 / 21 %
by quadrant, 34 / 33 / 33 % folded). ``python bench/analyses/axis_statistics.py --rscan-json 3RScan.json`` prints the
same figures for any 3RScan.json, generated or real.

The frame's +y is the view direction and +x its right: the 3DSSG labels name left (smaller x) and front (smaller
y) as such a viewer sees them (docs/formats.md). That choice of axis is an assumption of the model.
"""
from __future__ import annotations

import numpy as np

from oar_data.registry import HEADINGS
from oar_samplegen.rooms import Scene

ENTRANCE_P = 0.65
ENTRANCE_SPREAD_DEG = 35.0


def scan_heading(rng: np.random.Generator, scene: Scene, heading: str) -> float:
    """Yaw (radians, room frame) of the scanner's view when the scan starts; one or two draws of rng."""
    if heading not in HEADINGS:
        raise ValueError(f"heading: expected one of {', '.join(HEADINGS)}, got {heading!r}")
    door = next((o for o in scene.objects if o.label in ("door", "doorframe") and o.side is not None), None)
    if heading == "uniform" or door is None or rng.random() >= ENTRANCE_P:
        return float(rng.uniform(0, 2 * np.pi))
    normal = scene.sides[door.side].normal
    return float(np.arctan2(normal[1], normal[0]) + np.radians(rng.normal(0, ENTRANCE_SPREAD_DEG)))


def frame_yaw(view: float) -> float:
    """The room -> scan frame yaw that turns a view direction at yaw ``view`` onto the frame's +y."""
    return float(np.pi / 2 - view)
