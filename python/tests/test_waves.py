"""Wave tables from Python against a live simulated nanopositioner: a file
loads (the daemon checks it and says what it loaded), a wave beyond the
travel is refused with its code and the segment, one the package cannot
encode never leaves it, and a loaded wave starts and stops."""

import pathlib
import time

import pytest

import piezod

WAVES = pathlib.Path(__file__).resolve().parents[2] / "examples" / "waves"


def _learning(stage, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if stage.status()["iic_state_name"] == "learning":
            return
        time.sleep(0.2)
    pytest.fail("the nanopositioner never started learning")


def test_a_wave_file_loads_a_bad_one_is_refused_and_a_loaded_one_starts_and_stops(nanopositioner):
    with piezod.connect(nanopositioner) as stage:
        with pytest.raises(piezod.Rejected) as none:
            stage.show_wave()
        assert "no wave is loaded" in none.value.reason
        far = {"x": {"segments": [{"kind": "sine", "amplitude_nm": 9500.0, "frequency_hz": 50.0, "duration_s": 0.1}]}}
        with pytest.raises(piezod.Rejected) as refused:
            stage.load_wave(far)
        assert refused.value.code == 4  # out of range
        assert "x segment 1 (sine)" in refused.value.reason and "outside the travel" in refused.value.reason
        with pytest.raises(ValueError, match="no segment kind 'spline'"):
            stage.load_wave({"x": {"segments": [{"kind": "spline"}]}})
        loaded = stage.load_wave(WAVES / "points.toml")
        assert loaded.startswith("loaded: x over 2000 cycles"), loaded
        assert stage.show_wave().endswith("not playing")
        _learning(stage)
        assert "from the next boundary" in stage.start_wave()
        assert stage.show_wave().endswith("; playing")
        assert "stops at the end of its period" in stage.stop_wave()


def test_trigger_outputs_are_checked_by_the_daemon_and_an_on_target_line_follows_its_window(nanopositioner):
    with piezod.connect(nanopositioner) as stage:
        with pytest.raises(piezod.Rejected) as empty:
            stage.set_trigger_band(4, 10.0, 10.0)
        assert empty.value.code == 4 and "min below max" in empty.value.reason
        with pytest.raises(piezod.Rejected) as clock:
            stage.set_trigger_on_target(1)
        assert "0–2 carry the scan clocks" in clock.value.reason
        assert stage.set_trigger_band(4, -1000.0, 1000.0, inside=False).startswith("accepted")
        assert stage.set_trigger_on_target(5).startswith("accepted")
        assert "on-target line 5 too" in stage.set_on_target(5.0, 0.002)
        for line in (4, 5):
            assert stage.set_trigger_off(line).startswith("accepted")
        assert "line" not in stage.set_on_target(10.0, 0.01), "line 5 no longer follows"
