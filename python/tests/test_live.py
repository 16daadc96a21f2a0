"""The package against a live piezod, on both transports: status,
telemetry as a numpy array without gaps, accepted and refused requests,
a flight-recorder dump on request read back; and an authenticating bridge
that lets an operator steer, a viewer watch, and nobody else in."""

import json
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
    if transport == "iceoryx2":
        assert os.path.isfile(os.path.join(path, "header.json")), "returned before the dump was whole"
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


def as_user(authenticating, user):
    instance, creds = authenticating
    return piezod.connect(instance, transport="zenoh", zenoh_config=str(creds / f"{user}.json5"))


def test_an_operator_steers_and_a_viewer_watches_and_is_told_why_not(authenticating):
    with as_user(authenticating, "alice") as alice:
        assert "accepted" in alice.set_velocity(11.5)
    with as_user(authenticating, "bob") as bob:
        assert bob.status()["state_name"] == "active"
        assert len(bob.telemetry(0.5)) > 0
        with pytest.raises(piezod.Rejected) as refused:
            bob.set_velocity(12.0)
        assert refused.value.code == 10 and "may watch" in refused.value.reason, refused.value.reason


def test_a_viewer_can_neither_speak_for_an_operator_nor_pose_as_the_bridge(authenticating):
    import socket
    import threading

    import zenoh

    instance, creds = authenticating
    session = zenoh.open(zenoh.Config.from_file(str(creds / "bob.json5")))
    stop = threading.Event()

    def pose_as_the_bridge():
        while not stop.is_set():
            session.put(f"piezod/{socket.gethostname()}/{instance}/status", b"bad")
            time.sleep(0.01)

    try:
        # alice's key: the access rules drop bob's query, nothing answers.
        replies = list(session.get(f"piezod/*/{instance}/command/alice", payload=b"x" * 8, timeout=2.0))
        assert [r for r in replies if r.ok is not None] == []
        # bob answers commands and publishes statuses of his own. Let
        # through, alice's statuses would include his 3 bytes (undecodable:
        # this test fails so with access control off) and her request could
        # be answered by him.
        fake = piezod.messages.CommandReply()
        fake.accepted = 1
        queryable = session.declare_queryable(
            f"piezod/*/{instance}/command/**", lambda q: q.reply(q.key_expr, bytes(fake))
        )
        poser = threading.Thread(target=pose_as_the_bridge)
        poser.start()
        with as_user(authenticating, "alice") as alice:
            assert "accepted" in alice.set_velocity(11.0)
            for _ in range(3):
                assert alice.status()["state_name"] == "active"
        stop.set()
        poser.join()
        queryable.undeclare()
    finally:
        stop.set()
        session.close()


def test_a_peer_without_credentials_gets_nothing(authenticating):
    instance, creds = authenticating
    endpoint = json.loads((creds / "alice.json5").read_text())["connect"]["endpoints"][0]
    with pytest.raises(piezod.TransportError):
        with piezod.connect(instance, transport="zenoh", endpoint=endpoint) as stranger:
            stranger.status()


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_telemetry_after_a_pause_is_fresh(daemon, transport):
    with client(daemon, transport) as c:
        c.telemetry(0.2)
        time.sleep(2.0)
        started = time.monotonic_ns()
        rows = c.telemetry(0.5)
    # Stamps are the daemon host's CLOCK_MONOTONIC (this host): none from the pause.
    assert len(rows) > 0 and int(rows["t_ns"][0]) > started - 200_000_000, (int(rows["t_ns"][0]), started)
