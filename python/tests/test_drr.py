"""DRRs from Python against the command line's `fluoreg drr`."""

import numpy as np
import pytest

import fluoreg

POSE = [4.0, -7.5, 3.0, 6.0, -4.0, 9.0]


@pytest.fixture(scope="module")
def phantom_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("phantom") / "phantom.nrrd"
    fluoreg.phantom(dims=(48, 48, 48), voxel_mm=4.0).write(path)
    return path


@pytest.mark.parametrize("renderer", ["siddon", "trilinear"])
def test_a_drr_equals_the_command_lines(cli, phantom_file, tmp_path, renderer):
    out = tmp_path / "drr.tif"
    cli("drr", "--volume", phantom_file, "--values", "mu", "--sid-mm", 850, "--sdd-mm", 1020,
        "--primary-deg", 30, "--secondary-deg", -10, "--detector-px", "96,80", "--pixel-mm", 2.5,
        "--pose", ",".join(map(str, POSE)), "--renderer", renderer, "--out", out)
    expected, spacing = fluoreg.read_image(out)
    volume = fluoreg.read_volume(phantom_file, values="mu")
    carm = fluoreg.CArm(850, 1020, 96, 80, 2.5, primary_deg=30, secondary_deg=-10)
    image = fluoreg.drr(volume, carm, POSE, renderer=renderer)
    assert image.shape == (80, 96) and image.dtype == np.float32
    assert expected.max() > 1.0, "the phantom is in the view"
    np.testing.assert_array_equal(image, expected)
    # The same pose as a 4x4 world_from_ct, and the same camera as a projection matrix.
    camera = carm.camera()
    again = fluoreg.Camera.from_projection_matrix(camera.projection_matrix, 96, 80, 2.5)
    matrix = pose_matrix(POSE, volume.centre)
    np.testing.assert_allclose(fluoreg.drr(volume, again, matrix, renderer=renderer), expected,
                               rtol=1e-4, atol=1e-4)


def pose_matrix(params, centre):
    """world_from_ct(x) = R (x - c) + c + t, R = Rx Ry Rz (the isocentre placement adds -c)."""
    from test_volume import rotation

    r = rotation(*params[3:])
    c = np.asarray(centre)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = -r @ c + c + np.asarray(params[:3]) - c
    return m


def test_projection_puts_the_isocentre_on_the_principal_point():
    camera = fluoreg.CArm(850, 1020, 101, 81, 1.0).camera()
    uv = camera.project([[0, 0, 0], [0, -900, 0]])
    np.testing.assert_allclose(uv[0], [50, 40], atol=1e-9)
    assert np.isnan(uv[1]).all(), "a point behind the source has no pixel"
    np.testing.assert_allclose(camera.source_mm, (0, -850, 0), atol=1e-9)


def test_bad_drr_arguments_raise():
    volume = fluoreg.phantom(dims=(16, 16, 16), voxel_mm=4.0)
    carm = fluoreg.CArm(850, 1020, 32, 32, 2.0)
    with pytest.raises(ValueError, match="renderer"):
        fluoreg.drr(volume, carm, [0] * 6, renderer="raytrace")
    with pytest.raises(ValueError, match="six parameters"):
        fluoreg.drr(volume, carm, [0] * 5)
    with pytest.raises(ValueError, match="world_from_ct"):
        fluoreg.drr(volume, carm, np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="pose\\[2\\]"):
        fluoreg.drr(volume, carm, [0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(TypeError, match="Camera or fluoreg.CArm"):
        fluoreg.drr(volume, "ap", [0] * 6)
    with pytest.raises(ValueError, match="sdd_mm"):
        fluoreg.CArm(850, 800, 32, 32, 2.0)
    with pytest.raises(ValueError, match="intensity_i0"):
        fluoreg.drr(volume, carm, [0] * 6, intensity_i0=-1.0)
