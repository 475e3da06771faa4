"""Volumes and images in and out: round trips, the no-copy view, bad input."""

import numpy as np
import pytest

import fluoreg


def rotation(rx, ry, rz):
    """Rx Ry Rz, degrees."""
    a, b, c = np.radians([rx, ry, rz])
    x = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    y = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    z = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return x @ y @ z


def test_a_volume_keeps_its_array_order_and_geometry_through_a_file(tmp_path):
    rng = np.random.default_rng(5)
    array = rng.normal(size=(4, 5, 6)).astype(np.float32)  # [k, j, i]
    direction = rotation(10, -20, 30)
    v = fluoreg.Volume(array, spacing=(0.5, 0.75, 2.0), origin=(-10, 20.5, 3.25), direction=direction)
    assert v.shape == (4, 5, 6)
    np.testing.assert_array_equal(v.array, array)
    same = fluoreg.Volume.from_array(array, (0.5, 0.75, 2.0), (-10, 20.5, 3.25), direction)
    np.testing.assert_array_equal(same.array, array)
    assert same.spacing == v.spacing and same.origin == v.origin
    # Voxel (i, j, k) = (5, 0, 0) is array[0, 0, 5]: i is the fastest index.
    assert v.array[0, 0, 5] == array[0, 0, 5]
    for ext in ["nrrd", "mha", "nii.gz"]:
        path = tmp_path / f"v.{ext}"
        v.write(path)
        back = fluoreg.read_volume(path)
        np.testing.assert_array_equal(back.array, array)
        np.testing.assert_allclose(back.spacing, v.spacing, atol=1e-6)
        np.testing.assert_allclose(back.origin, v.origin, atol=1e-5)
        np.testing.assert_allclose(back.direction, direction, atol=1e-6)


def test_the_array_is_a_read_only_view_of_the_volume():
    v = fluoreg.phantom(dims=(16, 16, 16), voxel_mm=4.0)
    a, b = v.array, v.array
    assert np.shares_memory(a, b), "no copy per access"
    assert not a.flags.writeable
    with pytest.raises(ValueError):
        a[0, 0, 0] = 1.0
    assert v.values == "mu"
    del v
    assert np.isfinite(a).all() and a.max() > 0, "the array keeps the volume alive"


def test_bad_volumes_raise_errors_naming_the_field(tmp_path):
    with pytest.raises(ValueError, match="3D array"):
        fluoreg.Volume(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="spacing"):
        fluoreg.Volume(np.zeros((4, 4, 4)), spacing=(1, -1, 1))
    with pytest.raises(ValueError, match="direction"):
        fluoreg.Volume(np.zeros((4, 4, 4)), direction=np.diag([1.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="finite"):
        fluoreg.Volume(np.full((4, 4, 4), np.nan))
    with pytest.raises(ValueError, match="values"):
        fluoreg.Volume(np.zeros((4, 4, 4)), values="kelvin")
    with pytest.raises(FileNotFoundError, match="missing.nii"):
        fluoreg.read_volume(tmp_path / "missing.nii")
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: float\ndimension: 3\n")
    with pytest.raises(OSError, match="bad.nrrd"):
        fluoreg.read_volume(bad)
