"""The observer: every way `oar predict` takes a pose, reduced to the frame θ the model sees the scene in.

Convention (docs/observer.md; frames in oar_data/frames.py): in the 3DSSG reference frame the implied observer
looks along +y with +x on its right, so ``left`` ⇔ Δx < 0 and ``front`` ⇔ Δy < 0. An observer whose heading (its
viewing direction projected on the floor, z up) has yaw ψ, counter-clockwise from +x, sees the scene in frame
θ = 90° − ψ: rotating the scene by θ turns that heading onto +y. All angles are degrees; positions metres.

Every pose form ends in ``Observer``: ``from_yaw``, ``from_heading``, ``from_look_at``, ``from_pose`` (a 3RScan
sequence ``frame-XXXXXX.pose.txt``). A pose that gives no floor heading (a vertical one, a singular matrix, a
look-at point on the observer) is a ``PoseError`` naming the option or file, the value and what was expected.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from oar_data.errors import MissingFileError, OARDataError
from oar_data.frames import cos_sin
from oar_data.jsonio import read_utf8

# A heading whose floor projection is shorter than this fraction of the direction's length is vertical: its yaw
# would be float noise (1e-3 is within 0.06° of straight up or down).
VERTICAL_TOL = 1e-3
# A rotation part further than this from orthonormal is not a camera pose (same bound as rescan transforms).
POSE_ATOL = 1e-3


class PoseError(OARDataError, ValueError):
    """An observer pose (option or file) that gives no usable floor heading. ``path`` is the option or the file."""


@dataclass(frozen=True)
class Observer:
    """yaw: ψ in (-180, 180]; theta: θ = 90 − ψ in [0, 360) (both degrees, exact for whole-degree yaws);
    heading: (2,) unit floor direction (cos ψ, sin ψ); position: (3,) metres or None; source: the option used."""

    yaw: float
    theta: float
    heading: tuple[float, float]
    position: tuple[float, float, float] | None
    source: str
    detail: dict | None = None

    def to_json(self) -> dict:
        """The pose as graph.json records it."""
        out = {"source": self.source, "yaw_deg": self.yaw, "theta_deg": self.theta, "heading": list(self.heading),
               "position": None if self.position is None else list(self.position)}
        out.update(self.detail or {})
        return out


def normalize_yaw(yaw: float) -> float:
    """Any angle -> (-180, 180] degrees (whole numbers stay whole)."""
    y = math.fmod(float(yaw), 360.0)
    if y <= -180.0:
        y += 360.0
    elif y > 180.0:
        y -= 360.0
    return y + 0.0  # no -0.0


def theta_from_yaw(yaw: float) -> float:
    """θ = 90° − ψ in [0, 360): the frame in which an observer of yaw ψ looks along +y."""
    t = math.fmod(90.0 - float(yaw), 360.0)
    return (t + 360.0 if t < 0 else t) + 0.0


def _vector(where: str, value, n: int, what: str) -> np.ndarray:
    """``value``: "x,y[,z]" text or a sequence of ``n`` numbers -> (n,) float64 finite, else PoseError."""
    parts = value.split(",") if isinstance(value, str) else list(value)
    try:
        v = np.array([float(p) for p in parts], dtype=np.float64)
    except (TypeError, ValueError):
        raise PoseError(where, f"{value!r}", f"{n} comma-separated numbers ({what})") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise PoseError(where, f"{value!r}", f"{n} finite comma-separated numbers ({what})")
    return v


def _yaw_of(where: str, direction: np.ndarray, what: str) -> float:
    """direction: (2,) or (3,) -> ψ of its floor projection in degrees; PoseError when it has none."""
    scale = float(np.abs(direction).max())  # the yaw does not depend on the length: scaled, 1e308 cannot overflow
    if scale == 0.0:
        raise PoseError(where, f"{what} {tuple(direction.tolist())}", "a direction of non-zero length")
    unit = direction / scale
    length, floor = float(np.linalg.norm(unit)), float(math.hypot(unit[0], unit[1]))
    if floor <= VERTICAL_TOL * length:
        raise PoseError(where, f"{what} {tuple(direction.tolist())} is vertical",
                        f"a direction with a floor (x, y) part: longer than {VERTICAL_TOL} of its length")
    return normalize_yaw(math.degrees(math.atan2(unit[1], unit[0])))


def _observer(yaw: float, position, source: str, detail: dict | None = None) -> Observer:
    yaw = normalize_yaw(yaw)
    c, s = cos_sin(yaw)  # exact for whole multiples of 90°
    pos = None if position is None else tuple(float(p) for p in position)
    return Observer(yaw=yaw, theta=theta_from_yaw(yaw), heading=(float(c), float(s)), position=pos,
                    source=source, detail=detail)


def from_yaw(yaw: float, position=None) -> Observer:
    """--yaw ψ (any finite angle, degrees); ``position`` (3,) optional (it only places the observer in pictures)."""
    if not isinstance(yaw, (int, float)) or isinstance(yaw, bool) or not math.isfinite(yaw):
        raise PoseError("--yaw", f"{yaw!r}", "a finite angle in degrees")
    pos = None if position is None else _vector("--observer", position, 3, "observer position X,Y,Z in metres")
    return _observer(float(yaw), pos, "yaw")


def from_heading(heading, position=None) -> Observer:
    """--heading X,Y: a floor-plane viewing direction (any length > 0)."""
    h = _vector("--heading", heading, 2, "floor-plane direction X,Y")
    pos = None if position is None else _vector("--observer", position, 3, "observer position X,Y,Z in metres")
    return _observer(_yaw_of("--heading", h, "heading"), pos, "heading", {"given_heading": h.tolist()})


def from_look_at(observer, look_at) -> Observer:
    """--observer X,Y,Z --look-at X,Y,Z: the heading is look_at − observer projected on the floor."""
    o = _vector("--observer", observer, 3, "observer position X,Y,Z in metres")
    t = _vector("--look-at", look_at, 3, "point looked at X,Y,Z in metres")
    if np.array_equal(o, t):
        raise PoseError("--look-at", f"{tuple(t.tolist())}", "a point other than the observer's position")
    with np.errstate(over="ignore"):
        offset = t - o
    if not np.all(np.isfinite(offset)):
        raise PoseError("--look-at", f"{tuple(t.tolist())} from {tuple(o.tolist())}",
                        "points whose difference is finite (positions in metres)")
    return _observer(_yaw_of("--look-at", offset, "look-at minus observer"), o, "look-at",
                     {"look_at": t.tolist()})


def read_pose(path: str | os.PathLike) -> np.ndarray:
    """A 3RScan sequence pose file (``frame-XXXXXX.pose.txt``: 4 lines of 4 numbers, row-major camera-to-world,
    metres) -> (4, 4) float64, checked rigid (rotation orthonormal within POSE_ATOL, det +1, last row 0 0 0 1)."""
    path = Path(path)
    expected = "a 3RScan camera pose: 4 lines of 4 numbers, a rigid camera-to-world matrix"
    if not path.is_file():
        raise MissingFileError(path, "pose file", expected)
    # The rule of every text input (oar_data.jsonio): UTF-8, a leading byte-order mark dropped (editors on Windows
    # write one; float() would refuse "\ufeff1"), a bad byte named by line and offset.
    text = read_utf8(path, PoseError, expected)
    rows = [line.split() for line in text.splitlines() if line.strip()]
    if len(rows) != 4 or any(len(r) != 4 for r in rows):
        raise PoseError(path, f"{len(rows)} lines of {[len(r) for r in rows][:6]} values", expected)
    try:
        m = np.array([[float(x) for x in r] for r in rows], dtype=np.float64)
    except ValueError:
        bad = next(x for r in rows for x in r if not _parses(x))
        raise PoseError(path, f"value {bad!r}", expected) from None
    why = pose_error(m)
    if why:
        raise PoseError(path, f"matrix {why}", expected)
    return m


def _parses(x: str) -> bool:
    try:
        float(x)
        return True
    except ValueError:
        return False


def pose_error(m: np.ndarray) -> str | None:
    """Why the (4, 4) matrix ``m`` is not a rigid camera-to-world pose, or None."""
    if not np.all(np.isfinite(m)):
        return "with non-finite values"
    if np.abs(m[3] - [0, 0, 0, 1]).max() > POSE_ATOL:
        return f"last row {m[3].tolist()} (not 0 0 0 1)"
    r = m[:3, :3]
    det, dev = float(np.linalg.det(r)), float(np.abs(r.T @ r - np.eye(3)).max())
    if abs(det) < 1e-9:
        return f"singular (det of the rotation part {det:.3g})"
    if dev > POSE_ATOL or det < 0:
        return f"not a rotation (max|R^T R - I| = {dev:.3g}, det = {det:.3g})"
    return None


def from_pose(path: str | os.PathLike, to_reference: np.ndarray | None = None, scan_id: str | None = None,
              transform_source: str | None = None) -> Observer:
    """--pose FILE: the camera's optical axis (+z in camera coordinates, ``R[:, 2]`` in the scan's frame)
    projected on the floor. ``to_reference`` (4, 4), the scan's 3RScan.json rescan -> reference transform, moves
    the pose into the reference frame first (identity for a reference scan)."""
    m = read_pose(path)
    if to_reference is not None:
        m = np.asarray(to_reference, dtype=np.float64) @ m
    axis, position = m[:3, 2], m[:3, 3]
    yaw = _yaw_of(str(path), axis, "optical axis (camera +z)")
    detail = {"pose_file": str(path), "optical_axis": axis.tolist(),
              "moved_to_reference": None if to_reference is None else {"scan": scan_id, "by": transform_source}}
    return _observer(yaw, position, "pose", detail)
