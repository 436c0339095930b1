"""pipelines.inputs.observer: the pose forms -> ψ and θ = 90° − ψ, checked against the frame convention of
oar_data.frames and against the table written in docs/observer.md."""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from oar_data.frames import rotate_points, rotation_z, sign_agrees
from pipelines.inputs.observer import (
    PoseError,
    from_heading,
    from_look_at,
    from_pose,
    from_yaw,
    normalize_yaw,
    read_pose,
    theta_from_yaw,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "observer.md"


def camera_pose(yaw_deg: float, pitch_deg: float = -30.0, position=(1.0, 2.0, 1.5)) -> np.ndarray:
    """(4, 4) camera-to-world of a camera whose optical axis (+z) has floor yaw ψ and is tilted ``pitch`` (down
    < 0); image x (+x) to its right, image y (+y) down, as depth cameras (and 3RScan's sequences) have them."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    forward = np.array([math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), math.sin(p)])
    right = np.array([math.sin(y), -math.cos(y), 0.0])
    down = np.cross(forward, right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, forward, position
    return m


def write_pose(path: Path, m: np.ndarray) -> Path:
    path.write_text("\n".join(" ".join(f"{v:.9f}" for v in row) for row in m) + "\n")
    return path


@pytest.mark.parametrize("yaw, theta", [(90, 0.0), (0, 90.0), (-90, 180.0), (180, 270.0), (270, 180.0), (450, 0.0),
                                        (30, 60.0), (-135.5, 225.5)])
def test_theta_is_ninety_minus_yaw_in_0_360(yaw, theta):
    assert theta_from_yaw(yaw) == theta
    assert from_yaw(yaw).theta == theta
    assert -180 < from_yaw(yaw).yaw <= 180 and normalize_yaw(-180) == 180


@pytest.mark.parametrize("yaw", [0.0, 90.0, 180.0, -90.0, 33.0, -121.5, 200.0])
def test_in_frame_theta_the_observer_looks_along_plus_y_and_the_directions_follow_frames_py(yaw):
    """The heading turns onto +y and the observer's right onto +x; then frames.py's own predicate signs say
    that what lies on the observer's left (ahead, nearer, ...) is `left` (`behind`, `front`, ...)."""
    obs = from_yaw(yaw)
    h = np.array([*obs.heading, 0.0])
    right = np.array([obs.heading[1], -obs.heading[0], 0.0])  # the heading turned 90° clockwise seen from above
    r = rotation_z(obs.theta)
    np.testing.assert_allclose(r @ h, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ right, [1, 0, 0], atol=1e-12)
    for name, displacement in (("left", -right), ("right", right), ("front", -h), ("behind", h)):
        d = rotate_points(displacement[None], obs.theta)  # Δμ = μ_subject − μ_object, in frame θ
        assert sign_agrees(name, d[:, :2])[0], (yaw, name)


def test_the_convention_table_of_the_doc_holds():
    rows = re.findall(r"^\| *(-?\d+)° *\| *\(([-\d., ]+)\) *\| *(\d+)° *\| *([+-][xy]) *\| *([+-][xy]) *\|$",
                      DOC.read_text(), re.M)
    assert len(rows) == 4
    axes = {"+x": (1, 0), "-x": (-1, 0), "+y": (0, 1), "-y": (0, -1)}
    for yaw, heading, theta, left, ahead in rows:
        obs = from_heading(heading)
        assert obs.yaw == normalize_yaw(float(yaw)) and obs.theta == float(theta)
        left_d = np.array([[*axes[left], 0.0]])  # a subject on the observer's left: Δμ along this axis
        ahead_d = np.array([[*axes[ahead], 0.0]])
        assert sign_agrees("left", rotate_points(left_d, obs.theta)[:, :2])[0]
        assert sign_agrees("behind", rotate_points(ahead_d, obs.theta)[:, :2])[0]  # farther ahead: behind


@pytest.mark.parametrize("yaw", [0.0, 90.0, -90.0, 180.0, 12.5, -160.0, 75.0])
def test_the_pose_forms_agree(yaw, tmp_path):
    base = from_yaw(yaw)
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    forms = [from_heading((3 * c, 3 * s)), from_heading(f"{c!r},{s!r}"),
             from_look_at((1.0, 2.0, 1.5), (1.0 + 2 * c, 2.0 + 2 * s, 0.2)),
             from_pose(write_pose(tmp_path / "frame-000000.pose.txt", camera_pose(yaw)))]
    for obs in forms:
        assert obs.yaw == pytest.approx(base.yaw, abs=1e-6)
        assert math.cos(math.radians(obs.theta - base.theta)) == pytest.approx(1.0, abs=1e-12)
    assert forms[3].position == pytest.approx((1.0, 2.0, 1.5)) and forms[3].source == "pose"


def test_a_rescan_pose_is_moved_by_its_transform(tmp_path):
    t = np.eye(4)
    t[:3, :3] = rotation_z(90)  # rescan -> reference: a quarter turn counter-clockwise
    t[:3, 3] = (0.5, -0.25, 0.0)
    obs = from_pose(write_pose(tmp_path / "p.txt", camera_pose(10.0, position=(1, 0, 1))), t, "scan", "3RScan.json")
    assert obs.yaw == pytest.approx(100.0) and obs.theta == pytest.approx(350.0)
    assert obs.position == pytest.approx((0.5, 0.75, 1.0))
    assert obs.to_json()["moved_to_reference"] == {"scan": "scan", "by": "3RScan.json"}


def test_the_observer_records_its_pose():
    j = from_look_at("0,0,1.6", "1,1,0").to_json()
    assert j["source"] == "look-at" and j["yaw_deg"] == pytest.approx(45) and j["theta_deg"] == pytest.approx(45)
    assert j["position"] == [0, 0, 1.6] and j["look_at"] == [1, 1, 0]


def test_bad_poses_are_named_errors(tmp_path):
    down = camera_pose(0.0, pitch_deg=-90.0)
    singular = np.eye(4)
    singular[:3, :3] = 0
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    scaled = np.diag([2.0, 2.0, 2.0, 1.0])
    cases = [
        (lambda: from_pose(write_pose(tmp_path / "down.txt", down)), "down.txt", "vertical"),
        (lambda: from_pose(write_pose(tmp_path / "singular.txt", singular)), "singular.txt", "singular"),
        (lambda: from_pose(write_pose(tmp_path / "mirror.txt", mirrored)), "mirror.txt", "not a rotation"),
        (lambda: from_pose(write_pose(tmp_path / "scaled.txt", scaled)), "scaled.txt", "not a rotation"),
        (lambda: from_look_at("1,2,3", "1,2,3"), "--look-at", "other than the observer"),
        (lambda: from_look_at("1,2,3", "1,2,0"), "--look-at", "vertical"),
        (lambda: from_heading("0,0"), "--heading", "non-zero length"),
        (lambda: from_heading("1,x"), "--heading", "2 comma-separated numbers"),
        (lambda: from_heading("1,nan"), "--heading", "finite"),
        (lambda: from_heading("1,0,0"), "--heading", "2 finite"),
        (lambda: from_look_at("1,2", "1,2,3"), "--observer", "3 finite"),
        (lambda: from_yaw(float("inf")), "--yaw", "finite angle"),
    ]
    for call, where, says in cases:
        with pytest.raises(PoseError) as e:
            call()
        assert where in str(e.value) and says in str(e.value), str(e.value)
        assert isinstance(e.value, ValueError)


@pytest.mark.parametrize("text, says", [("1 0 0\n0 1 0\n0 0 1\n", "3 lines"), ("1 0 0 0\n" * 3 + "0 0 0 x\n", "'x'"),
                                        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 1 1\n", "last row"),
                                        ("1 0 0 0\n0 1 0 0\n0 0 1 nan\n0 0 0 1\n", "non-finite")])
def test_malformed_pose_files_name_the_file_and_what_is_wrong(tmp_path, text, says):
    path = tmp_path / "frame-000007.pose.txt"
    path.write_text(text)
    with pytest.raises(PoseError, match=re.escape(str(path))) as e:
        read_pose(path)
    assert says in str(e.value) and "4 lines of 4 numbers" in str(e.value)
