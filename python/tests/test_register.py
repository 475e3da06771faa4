"""Registrations from Python against `fluoreg register`, and the ITK transform file."""

import json

import numpy as np
import pytest

import fluoreg

TRUTH = [3.0, -2.0, 4.0, 2.0, -3.0, 1.5]
CARMS = {"ap": 0.0, "lateral": 90.0}


@pytest.fixture(scope="module")
def case(tmp_path_factory, cli):
    """A phantom case: targets rendered by `fluoreg drr` at TRUTH, a case file naming them."""
    d = tmp_path_factory.mktemp("case")
    fluoreg.phantom(dims=(64, 64, 64), voxel_mm=3.0).write(d / "phantom.nrrd")
    views = []
    for name, primary in CARMS.items():
        cli("drr", "--volume", d / "phantom.nrrd", "--values", "mu", "--primary-deg", primary,
            "--detector-px", 96, "--pixel-mm", 2.0, "--renderer", "trilinear",
            "--pose", ",".join(map(str, TRUTH)), "--out", d / f"{name}.tif")
        views.append(f"""
[[view]]
name = "{name}"
image = "{name}.tif"
pixel_spacing_mm = [2.0, 2.0]
carm = {{ sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = {primary} }}
""")
    (d / "case.toml").write_text(f"""
[volume]
path = "phantom.nrrd"
values = "mu"
{''.join(views)}
[start]
translation_mm = [0.0, 0.0, 0.0]
rotation_deg = [0.0, 0.0, 0.0]

[truth]
translation_mm = {TRUTH[:3]}
rotation_deg = {TRUTH[3:]}

[method]
optimizer = "simplex"
levels = 2
""")
    cli("register", d / "case.toml", "--out", d / "out")
    return d


def test_register_case_reaches_the_command_lines_answer(case):
    cli_result = json.loads((case / "out" / "result.json").read_text())["result"]
    events = []
    result = fluoreg.register_case(case / "case.toml", progress=events.append)
    np.testing.assert_allclose(result.world_from_ct, cli_result["found_world_from_ct"], atol=1e-9)
    np.testing.assert_allclose(result.pose, cli_result["found_params_user"], atol=1e-9)
    assert result.drr_count == cli_result["drr_count"]
    assert result.tre_mm < 0.5, f"TRE {result.tre_mm} mm from {result.initial_tre_mm} mm"
    assert result.initial_tre_mm > 3.0
    # Progress: one event per level and per iteration, as the history records them.
    assert [e["level"] for e in events if e["event"] == "level"] == [1, 0]
    assert sum(e["event"] == "iteration" for e in events) == len(result.history)
    assert [lv["level"] for lv in result.levels] == [1, 0]
    assert result.verdict in ("ok", "doubtful", "failed")
    record = result.to_dict()
    assert record["optimizer"] == "simplex" and record["drr_count"] == result.drr_count


def test_register_from_arrays_equals_register_case(case):
    loaded = fluoreg.load_case(case / "case.toml")
    assert [v.name for v in loaded.views] == ["ap", "lateral"]
    volume = fluoreg.read_volume(case / "phantom.nrrd", values="mu")
    views = []
    for name, primary in CARMS.items():
        image, _ = fluoreg.read_image(case / f"{name}.tif")
        carm = fluoreg.CArm(850, 1020, 96, 96, 2.0, primary_deg=primary)
        views.append(fluoreg.View(name, carm, image))
    result = fluoreg.register(volume, views, [0] * 6, method=loaded.method, truth=TRUTH)
    expected = fluoreg.register_case(loaded)
    np.testing.assert_allclose(result.world_from_ct, expected.world_from_ct, atol=1e-9)
    assert result.tre_mm == pytest.approx(expected.tre_mm, abs=1e-9)
    np.testing.assert_allclose(result.ct_from_world @ result.world_from_ct, np.eye(4), atol=1e-12)


def test_the_transform_file_maps_points_as_fluoregs_matrix_does(case):
    sitk = pytest.importorskip("SimpleITK")
    transform = sitk.ReadTransform(str(case / "out" / "result.tfm"))
    world_from_ct = np.array(json.loads((case / "out" / "result.json").read_text())["result"]["found_world_from_ct"])
    rng = np.random.default_rng(1)
    for x_ct in rng.uniform(-90, 90, size=(5, 3)):
        x_world = world_from_ct[:3, :3] @ x_ct + world_from_ct[:3, 3]
        # ITK's resampling direction: a world point to the CT point found there.
        np.testing.assert_allclose(transform.TransformPoint(tuple(x_world)), x_ct, atol=1e-9)
    # Resampled with the transform onto the CT's own grid moved by the pose, the phantom is
    # unchanged: the file and the matrix describe the same motion.
    phantom = sitk.ReadImage(str(case / "phantom.nrrd"))
    r = world_from_ct[:3, :3]
    moved = sitk.Image(phantom.GetSize(), sitk.sitkFloat32)
    moved.SetSpacing(phantom.GetSpacing())
    moved.SetOrigin(tuple(r @ np.array(phantom.GetOrigin()) + world_from_ct[:3, 3]))
    moved.SetDirection(tuple((r @ np.array(phantom.GetDirection()).reshape(3, 3)).ravel()))
    back = sitk.GetArrayFromImage(sitk.Resample(phantom, moved, transform, sitk.sitkLinear))
    inner = (slice(8, -8),) * 3
    np.testing.assert_allclose(back[inner], sitk.GetArrayFromImage(phantom)[inner], atol=1e-4)


def test_pictures_in_nrrd_open_in_simpleitk_on_the_detector(case, cli):
    sitk = pytest.importorskip("SimpleITK")
    cli("register", case / "case.toml", "--out", case / "nrrd", "--pictures", "nrrd")
    target = sitk.ReadImage(str(case / "nrrd" / "target_lateral.nrrd"))
    assert target.GetSize() == (96, 96, 1)
    camera = fluoreg.CArm(850, 1020, 96, 96, 2.0, primary_deg=90).camera()
    # Pixel (u, v) of the file is where the camera's ray through (u, v) meets the detector.
    for u, v in [(0, 0), (95, 0), (40, 70)]:
        p = np.array(target.TransformIndexToPhysicalPoint((u, v, 0)))
        np.testing.assert_allclose(camera.project([p])[0], [u, v], atol=1e-6)
    image, _ = fluoreg.read_image(case / "lateral.tif")
    np.testing.assert_array_equal(sitk.GetArrayFromImage(target)[0], image)


def test_bad_registration_arguments_raise(case, tmp_path):
    volume = fluoreg.phantom(dims=(16, 16, 16), voxel_mm=4.0)
    carm = fluoreg.CArm(850, 1020, 32, 32, 2.0)
    with pytest.raises(ValueError, match="shape"):
        fluoreg.View("ap", carm, np.zeros((31, 32)))
    view = fluoreg.View("ap", carm, fluoreg.drr(volume, carm, [0] * 6))
    with pytest.raises(ValueError, match="optimizer"):
        fluoreg.register(volume, [view], [0] * 6, method="gradient-descent")
    with pytest.raises(ValueError, match="unknown field"):
        fluoreg.register(volume, [view], [0] * 6, method={"levls": 2})
    with pytest.raises(ValueError, match="mrf_labels"):
        fluoreg.register(volume, [view], [0] * 6, method={"mrf_labels": 4})
    # The name before 0.2.0 is still read, with a DeprecationWarning naming the new one.
    with pytest.warns(DeprecationWarning, match="mrf_labels"):
        with pytest.raises(ValueError, match="mrf_labels"):
            fluoreg.register(volume, [view], [0] * 6, method={"labels": 4})
    with pytest.raises(ValueError, match="intensity model"):
        fluoreg.View("ap", carm, np.zeros((32, 32)), intensity="log")
    flat = fluoreg.View("ap", carm, np.zeros((32, 32)))
    with pytest.raises(ValueError, match="constant"):
        fluoreg.register(volume, [flat], [0] * 6)

    def stop(event):
        raise KeyboardInterrupt("stop")

    with pytest.raises(KeyboardInterrupt):
        fluoreg.register(volume, [view], [0] * 6, method={"optimizer": "simplex", "levels": 1}, progress=stop)
    bad = tmp_path / "case.toml"
    bad.write_text((case / "case.toml").read_text().replace('values = "mu"', 'values = "kelvin"'))
    with pytest.raises(OSError, match="case.toml"):
        fluoreg.load_case(bad)


def test_start_global_needs_no_start_pose_and_equals_the_command_line(case, cli):
    """The case's truth (3 mm, 4 degrees from zero) found with no start; the same answer as
    `fluoreg register --start global`."""
    loaded = fluoreg.load_case(case / "case.toml")
    volume = fluoreg.read_volume(case / "phantom.nrrd", values="mu")
    views = []
    for name, primary in CARMS.items():
        image, _ = fluoreg.read_image(case / f"{name}.tif")
        views.append(fluoreg.View(name, fluoreg.CArm(850, 1020, 96, 96, 2.0, primary_deg=primary), image))
    events = []
    result = fluoreg.register(volume, views, "global", method=loaded.method, truth=TRUTH,
                              progress=events.append)
    assert result.tre_mm < 1.0, f"TRE {result.tre_mm} mm"
    assert any(e["event"] == "global" for e in events)
    record = result.to_dict()
    assert record["global"]["candidates"][0]["distance_mm"] == 0.0
    cli("register", case / "case.toml", "--start", "global", "--out", case / "global")
    cli_result = json.loads((case / "global" / "result.json").read_text())
    assert cli_result["start_search"] == "global" and "initial_params_user" not in cli_result
    np.testing.assert_allclose(result.world_from_ct, cli_result["result"]["found_world_from_ct"],
                               atol=1e-9)
    with pytest.raises(ValueError, match="start"):
        fluoreg.register(volume, views, "local")
    # A region narrows the search; a bad one, or one beside a pose, is refused.
    narrow = fluoreg.register(volume, views, "global", method=loaded.method,
                              region={"orientation": "head-first", "tilt_deg": 20.0})
    assert narrow.to_dict()["global"]["region"]["tilt_deg"] == 20.0
    with pytest.raises(ValueError, match="tilt_deg"):
        fluoreg.register(volume, views, "global", region={"tilt_deg": 120.0})
    with pytest.raises(ValueError, match="region"):
        fluoreg.register(volume, views, [0] * 6, region={"tilt_deg": 20.0})
