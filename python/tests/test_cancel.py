"""Stopping a registration from Python: Ctrl-C (KeyboardInterrupt) and a progress callback."""

import _thread
import threading
import time

import pytest

import fluoreg

# The interrupt must be seen within this long, or one finest-level DRR batch if longer: the
# library checks its token before each batch of DRRs (fluoreg::Cancel).
BOUND_S = 0.2


@pytest.fixture(scope="module")
def long_case():
    """A registration of several seconds: a 128^3 phantom, two 256 px views, a start far off
    and a tight tolerance, the simplex on every level (no early stop)."""
    volume = fluoreg.phantom(dims=(128, 128, 128), voxel_mm=1.5)
    views = []
    for name, primary in (("ap", 0.0), ("lateral", 90.0)):
        carm = fluoreg.CArm(850, 1020, 256, 256, 1.0, primary_deg=primary)
        views.append(fluoreg.View(name, carm, fluoreg.drr(volume, carm, [3, -2, 4, 2, -3, 1.5])))
    method = {"optimizer": "simplex", "levels": 4, "max_iterations_per_level": 5000,
              "tolerance": [1e-6] * 6}
    return volume, views, method


def timed_register(volume, views, method, **kwargs):
    started = time.perf_counter()
    try:
        fluoreg.register(volume, views, [25, -20, 15, 8, -6, 5], method=method, **kwargs)
        return None, time.perf_counter() - started
    except BaseException as e:  # noqa: BLE001 - the test looks at what was raised
        return e, time.perf_counter() - started


def test_keyboard_interrupt_stops_a_registration_within_the_bound(long_case):
    volume, views, method = long_case
    # How long a finest-level batch takes here: the bound's other half.
    # One chunk of DRRs: 2^20 pixels, 16 DRRs of 256 x 256 px.
    batch_s = min(fluoreg.time_drr(volume, views[0].camera, [0] * 6, "trilinear", 3)) * 16
    interrupted_at = []

    def interrupt():
        interrupted_at.append(time.perf_counter())
        _thread.interrupt_main()

    timer = threading.Timer(1.0, interrupt)
    timer.start()
    error, elapsed = timed_register(volume, views, method)
    raised_at = time.perf_counter()
    if not interrupted_at:
        timer.cancel()
        pytest.fail(f"the registration ended in {elapsed:.2f} s, before the interrupt: {error!r}")
    timer.join()
    assert isinstance(error, KeyboardInterrupt), f"expected KeyboardInterrupt, got {error!r}"
    latency = raised_at - interrupted_at[0]
    assert latency < max(BOUND_S, batch_s), f"raised {latency:.3f} s after the interrupt"
    # The process is usable: the same registration, uninterrupted, finishes with a result.
    quick = dict(method, max_iterations_per_level=200, tolerance=[0.05] * 6, levels=3)
    result = fluoreg.register(volume, views, [3, -2, 4, 2, -3, 1.5], method=quick)
    assert result.verdict in ("ok", "doubtful", "failed")


def test_a_progress_callback_that_raises_stops_the_registration(long_case):
    volume, views, method = long_case
    calls = []

    def stop_after_a_while(event):
        calls.append(time.perf_counter())
        if calls[-1] - calls[0] > 0.5:
            raise RuntimeError("enough")

    error, elapsed = timed_register(volume, views, method, progress=stop_after_a_while)
    assert isinstance(error, RuntimeError) and "enough" in str(error)
    # Stopped soon after it raised, not at the end of the registration.
    assert time.perf_counter() - calls[-1] < max(BOUND_S, 1.0), elapsed
