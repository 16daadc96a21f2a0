"""The package against a live piezod, on both transports: status,
telemetry as a numpy array without gaps, accepted and refused requests."""

import math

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
