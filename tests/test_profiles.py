"""Robot profiles: defaults, the camera mount, and clear errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest

from catviz.core.errors import CatvizError
from catviz.core.terrain import TERRAIN_NAMES
from catviz.profiles import get_profile, load_profiles
from tests._cli import catviz


def test_shipped_profiles_and_footprints():
    profiles = load_profiles()
    assert set(profiles) == {"wheeled", "legged", "differential", "atv", "car"}
    assert profiles["wheeled"].footprint_width_m == 0.5
    assert profiles["car"].footprint_width_m == 1.6  # the KITTI street's car
    assert profiles["legged"].footprint_width_m == 0.6
    assert profiles["atv"].footprint_width_m == 1.3
    for p in profiles.values():
        assert p.traversability.shape == (len(TERRAIN_NAMES),)


def test_camera_mount_gives_an_optical_frame_looking_forward_and_down():
    T = get_profile("wheeled").T_base_cam
    z_axis = T[:3, 2]  # optical z (viewing direction) in base_link
    assert z_axis[0] > 0.9 and z_axis[2] < 0  # forward, pitched down
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # optical x = -base y
    assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-12


def test_bad_profiles_files(tmp_path):
    with pytest.raises(CatvizError, match=r"unknown robot profile 'hover'.*wheeled"):
        get_profile("hover")
    bad = tmp_path / "p.toml"
    bad.write_text("[profiles.x]\nfootprint_width_m = 1\n[profiles.x.traversability]\npaved = 1\n")
    with pytest.raises(CatvizError, match="traversability must list exactly"):
        load_profiles(bad)
    bad.write_text("not = [toml")
    with pytest.raises(CatvizError, match="not valid TOML"):
        load_profiles(bad)
    with pytest.raises(CatvizError, match="robot profiles file not found"):
        load_profiles(tmp_path / "missing.toml")


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            "footprint_width_m = ",
            'footprint_width_m = "wide" #',
            "footprint_width_m must be a number",
        ),
        ("footprint_width_m = ", "footprint_width_m = -1 #", r"footprint_width_m = -1 must be"),
        ("max_slope_deg = ", "max_slope_deg = 120 #", r"max_slope_deg = 120 must be finite and in"),
        ("horizon_s = ", "horizon_s = nan #", "horizon_s = nan must be finite"),
        (
            "xyz = [0.20, 0.0, 0.50]",
            "xyz = [0.1, 0.2]",
            r"camera_mount: xyz must be a list of three",
        ),
        ("rpy_deg = [0.0, 12.0, 0.0]", "rpy_deg = [0, inf, 0]", r"rpy_deg = inf must be finite"),
        (
            "min_turn_radius_m = 0.5\n",
            'min_turn_radius_m = 0.5\nclear_line = "no"\n',
            "clear_line must be true or false",
        ),
        (
            "min_turn_radius_m = 0.5\n",
            "min_turn_radius_m = true\n",
            "planner: min_turn_radius_m must be a number, got True",
        ),
        ("min_turn_radius_m = 0.5\n", 'min_turn_radius_m = "0.5"\n', "must be a number"),
        # traversability values: a number in [0, 1], not NaN, a boolean or a string
        ("paved = 1.0\ndirt = 0.8", "paved = nan\ndirt = 0.8", "paved = nan must be finite"),
        ("paved = 1.0\ndirt = 0.8", "paved = true\ndirt = 0.8", "paved must be a number"),
        ("paved = 1.0\ndirt = 0.8", 'paved = "1.0"\ndirt = 0.8', "paved must be a number"),
        ("paved = 1.0\ndirt = 0.8", "paved = 1.5\ndirt = 0.8", r"paved = 1.5 must be finite"),
        # seconds and metres a robot could have (1e300 s overflowed as nanoseconds)
        ("horizon_s = ", "horizon_s = 1e300 #", r"horizon_s = 1e\+300 must be finite and in"),
        ("footprint_width_m = ", "footprint_width_m = 1e9 #", "footprint_width_m = 1e"),
    ],
)
def test_profile_values_are_checked_one_line_each(tmp_path, old, new, message):
    from catviz.profiles import DEFAULT_PROFILES_PATH as PROFILES_FILE

    text = PROFILES_FILE.read_text()
    assert old in text
    bad = tmp_path / "p.toml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(CatvizError, match=message) as err:
        load_profiles(bad)
    assert "[profiles." in str(err.value) and "\n" not in str(err.value)


def test_an_error_with_brackets_reaches_the_terminal_whole(tmp_path):
    # Rich would read "[profiles.wheeled]" as markup and drop it from the error line.

    from catviz.profiles import DEFAULT_PROFILES_PATH as PROFILES_FILE

    bad = tmp_path / "p.toml"
    text = PROFILES_FILE.read_text().replace("xyz = [0.20, 0.0, 0.50]", "xyz = [0.1, 0.2]", 1)
    bad.write_text(text)
    run = catviz("profiles", "show", "--profiles-file", bad)
    assert run.returncode == 2
    assert "[profiles.wheeled].camera_mount: xyz must be a list" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_ground_truth_only_ids_follow_the_terrain_classes():
    from catviz.core.terrain import GT_CLASSES, PERSON, SKY, TERRAIN_CLASSES

    assert [c.id for c in TERRAIN_CLASSES] == list(range(len(TERRAIN_CLASSES)))
    assert (SKY.id, PERSON.id) == (len(TERRAIN_CLASSES), len(TERRAIN_CLASSES) + 1)
    assert len({c.id for c in GT_CLASSES}) == len(GT_CLASSES)


def test_clear_line_defaults_on_and_a_file_can_turn_it_off(tmp_path):
    from catviz.profiles import DEFAULT_PROFILES_PATH as PROFILES_FILE

    assert load_profiles()["wheeled"].planner.clear_line is True
    text = PROFILES_FILE.read_text().replace(
        "min_turn_radius_m = 0.5\n", "min_turn_radius_m = 0.5\nclear_line = false\n", 1
    )
    path = tmp_path / "p.toml"
    path.write_text(text)
    assert load_profiles(path)["wheeled"].planner.clear_line is False


@pytest.mark.parametrize(
    "name", ["x/../../victim", "../up", ".hidden", "-flag", "a b", "a.b", "é", "x" * 65]
)
def test_a_profile_name_that_could_leave_its_folder_is_refused(tmp_path, name):
    from catviz.profiles import DEFAULT_PROFILES_PATH as PROFILES_FILE

    text = PROFILES_FILE.read_text().replace("[profiles.atv", f'[profiles."{name}"')
    bad = tmp_path / "p.toml"
    bad.write_text(text)
    with pytest.raises(CatvizError, match="a name must be 1 to 64 letters") as err:
        load_profiles(bad)
    assert "\n" not in str(err.value)
