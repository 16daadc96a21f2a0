"""The package against a live piezod, on both transports: status,
telemetry as a numpy array without gaps, accepted and refused requests,
a flight-recorder dump on request read back."""

import math
import os
import time

import numpy as np
import pytest

import piezod

TRANSPORTS = ["iceoryx2", "zenoh"]


def client(daemon, transport):
    instance, endpoint = daemon
    if transport == "zenoh":
        return piezod.connect(instance, transport="zenoh", endpoint=endpoint)
    return piezod.connect(instance)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_status_names_the_state(daemon, transport):
    with client(daemon, transport) as c:
        s = c.status()
    assert s["state_name"] == "active"
    assert s["version"] == piezod.messages.VERSION
    assert s["axes"] == 1
    assert math.isfinite(s["rms_error_nm"])


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_telemetry_is_one_row_per_sample_without_gaps(daemon, transport):
    with client(daemon, transport) as c:
        rows = c.telemetry(2.0)
    assert rows.dtype == piezod.SAMPLE_DTYPE
    assert len(rows) > 4000 * 1.5, len(rows)
    assert np.all(np.diff(rows["k"]) == 1), "consecutive cycles, none lost"
    assert rows["volts"].shape == (len(rows), 4)
    assert np.all(rows["more_axes"]["r_nm"] == 0.0), "one axis"
    assert 0.1 < rows["e_nm"].std() < 50.0


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_stream_accounts_for_gaps(daemon, transport):
    with client(daemon, transport) as c:
        batches = [b for _, b in zip(range(50), c.stream())]
    assert len(batches) == 50
    assert sum(b.sequence_gap for b in batches) == 0
    assert sum(b.lost_samples for b in batches) == 0


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_valid_request_is_applied_and_a_bad_one_raises_with_its_code(daemon, transport):
    with client(daemon, transport) as c:
        assert "accepted" in c.set_velocity(11.0)
        with pytest.raises(piezod.Rejected) as nan:
            c.set_velocity(float("nan"))
        assert (nan.value.code, nan.value.name) == (3, "not finite")
        with pytest.raises(piezod.Rejected) as y:
            c.iic_reset(axis="y")
        assert y.value.code == 7, y.value.reason
        assert c.status()["state_name"] == "active", "the loop runs on"


def test_zenoh_needs_an_endpoint():
    with pytest.raises(ValueError):
        piezod.connect("x", transport="zenoh")


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_blackbox_dump_on_request_reads_back_as_numpy(daemon, transport):
    with client(daemon, transport) as c:
        path = c.save_blackbox()
    assert path.endswith("-request.blackbox"), path
    deadline = time.monotonic() + 10
    while not os.path.exists(os.path.join(path, "header.json")) and time.monotonic() < deadline:
        time.sleep(0.1)
    rec = piezod.blackbox.load(path)
    assert rec.header["reason"] == "piezoctl blackbox save"
    assert rec.complete and len(rec.cycles) == rec.header["cycles"] > 4000
    k = rec.cycles["k"]
    assert (np.diff(k) == 1).all(), "every cycle, none missing"
    assert set(rec.cycles["state"]) == {2}, "active throughout"
    assert np.isfinite(rec.cycles["volts"]).all() and (np.diff(rec.t_s) > 0).all()
    assert rec.header["device"]["backend"] == "sim" and rec.header["profile"]["toml"].startswith("stage")
