"""`fluoreg.Tracker`: a moving phantom followed frame by frame from Python."""

import numpy as np
import pytest

import fluoreg


def test_a_drifting_phantom_is_tracked_frame_by_frame():
    volume = fluoreg.phantom(dims=(64, 64, 64), voxel_mm=3.0)
    carms = [fluoreg.CArm(850, 1020, 96, 96, 3.0, primary_deg=p) for p in (0.0, 90.0)]
    base = np.array([2.0, -1.0, 1.0, 1.0, 0.0, -1.0])

    def frame(t):
        truth = base + np.array([2.0 * t, 0.0, 5.0 * t, 0.0, 0.0, 0.0])
        return truth, [fluoreg.drr(volume, c, truth, renderer="trilinear") for c in carms]

    truth, images = frame(0.0)
    views = [fluoreg.View(n, c, i) for n, c, i in zip(("ap", "lateral"), carms, images)]
    tracker = fluoreg.Tracker(volume, views, base + [2, -2, 1, 0, 1, 0], method={"levels": 2})
    first = tracker.update(images, time_s=0.0)
    assert first["status"] == "registered"
    for k in range(1, 6):
        t = k / 10
        truth, images = frame(t)
        f = tracker.update(images, time_s=t)
        assert f["frame"] == k and f["status"] == "tracked"
        assert f["verdict"] in ("ok", "doubtful"), f["reasons"]
        np.testing.assert_allclose(f["pose"][:3], truth[:3], atol=0.5)
        assert f["world_from_ct"].shape == (4, 4)
        assert 16 <= f["drrs_per_view"] <= 21
    assert not tracker.lost
    with pytest.raises(ValueError, match="one per view"):
        tracker.update(images[:1])
    with pytest.raises(ValueError, match="shape"):
        tracker.update([np.zeros((10, 10)), np.zeros((10, 10))])
