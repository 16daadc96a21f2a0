"""piezod.bluesky with bluesky's RunEngine against live simulated stages:
a step scan whose readbacks are on target, a move beyond the travel refused
by the daemon with the stage left where it was, a fault during a move that
fails its status, a raster fly scan with an event per pixel-clock pulse,
and the walking piezo over Zenoh as over iceoryx2."""

import math
import pathlib
import subprocess
import sys
import time

import pytest

pytest.importorskip("ophyd_async", reason="pip install ./python[bluesky]")

from bluesky import RunEngine  # noqa: E402
from bluesky.plans import rel_scan, scan  # noqa: E402
import bluesky.plan_stubs as bps  # noqa: E402
from bluesky.utils import FailedStatus  # noqa: E402
from event_model import unpack_event_page  # noqa: E402
from ophyd_async.plan_stubs import ensure_connected  # noqa: E402

import piezod  # noqa: E402
from piezod.bluesky import Fault, Nanopositioner, RasterScan, WalkingPiezo, fly_raster, hold  # noqa: E402


@pytest.fixture(scope="module")
def RE():
    return RunEngine({}, call_returns_result=True)


def _connected(RE, device):
    RE(ensure_connected(device))
    return device


def _events(RE, plan):
    """The events of the run `plan` makes, by stream."""
    docs = []
    RE(plan, lambda name, doc: docs.append((name, doc)))
    streams = {d["uid"]: d["name"] for n, d in docs if n == "descriptor"}
    out = {}
    for n, d in docs:
        # A flyer's collect emits pages of events.
        for event in [d] if n == "event" else unpack_event_page(d) if n == "event_page" else []:
            out.setdefault(streams[event["descriptor"]], []).append(event)
    return out


@pytest.fixture(scope="module")
def nanopositioner_stage(start_piezod, RE):
    """A nanopositioner of its own (this module loads waves and holds it),
    learning, its triangle off, as a connected device named `stage`."""
    with start_piezod("bluesky-iic", "nanopositioner-iic.toml") as instance:
        with piezod.connect(instance) as c:
            end = time.monotonic() + 30
            while c.status()["iic_state_name"] != "learning":
                assert time.monotonic() < end, "the nanopositioner never started learning"
                time.sleep(0.2)
        stage = _connected(RE, Nanopositioner(instance, name="stage"))
        RE(hold(stage))
        try:
            yield stage
        finally:
            stage.link.close()


def test_a_step_scan_reads_each_point_on_target(nanopositioner_stage, RE):
    stage = nanopositioner_stage
    window = RE(bps.rd(stage.x.on_target_window)).plan_result
    assert window == 10.0, "the profile's loop.on_target_window_nm"
    assert RE(bps.rd(stage.x.high_limit_travel)).plan_result == 9000.0, "iic.travel_nm"
    events = _events(RE, scan([], stage.x, -2000.0, 2000.0, 5))["primary"]
    assert len(events) == 5
    for event, target in zip(events, (-2000.0, -1000.0, 0.0, 1000.0, 2000.0)):
        got = event["data"]["stage-x"]
        assert abs(got - target) <= window, f"readback {got} nm at setpoint {target} nm"
    location = RE(bps.locate(stage.x)).plan_result["stage-x"]
    assert location["setpoint"] == 2000.0 and abs(location["readback"] - 2000.0) <= window


def test_the_nanopositioner_steps_over_zenoh_as_over_iceoryx2(nanopositioner_stage, start_bridge, RE):
    instance = nanopositioner_stage.link.instance
    with start_bridge(instance) as endpoint:
        remote = _connected(RE, Nanopositioner(instance, transport="zenoh", endpoint=endpoint, name="remote"))
        try:
            events = _events(RE, scan([], remote.x, 1500.0, -1500.0, 3))["primary"]
            got = [e["data"]["remote-x"] for e in events]
            assert all(abs(y - t) <= 10.0 for y, t in zip(got, (1500.0, 0.0, -1500.0))), got
        finally:
            remote.link.close()


def test_a_move_beyond_the_travel_is_refused_by_the_daemon_and_the_stage_stays(nanopositioner_stage, RE):
    stage = nanopositioner_stage
    RE(bps.mv(stage.x, 500.0))
    before = stage.link.axis(0).r_nm
    with pytest.raises(FailedStatus) as failed:
        RE(bps.mv(stage.x, 20_000.0))
    refused = failed.value.__cause__
    assert isinstance(refused, piezod.Rejected), repr(failed.value)
    assert refused.name == "out of range" and "iic.travel_nm" in refused.reason, refused
    time.sleep(0.3)
    assert stage.link.axis(0).r_nm == before == 500.0, "the reference held where it was"
    assert RE(bps.locate(stage.x)).plan_result["stage-x"]["setpoint"] == 500.0


def test_a_raster_fly_scan_gives_an_event_per_pixel_clock_at_its_pixel(nanopositioner_stage, RE):
    stage = nanopositioner_stage
    raster = RasterScan(pixels=8, lines=8, width_nm=4000.0, height_nm=4000.0, pixel_dwell_s=1.2e-3,
                        frames=2, learn_iterations=10)
    streams = _events(RE, fly_raster(stage.raster, raster))
    events = streams["stage-raster"]
    assert len(events) == 2 * 8 * 8
    pixels = [e["data"]["stage-raster-pixel"] for e in events]
    assert pixels == list(range(8)) * 16
    assert [e["data"]["stage-raster-frame"] for e in events] == [0] * 64 + [1] * 64
    ks = [e["data"]["stage-raster-k"] for e in events]
    dwell = round(1.2e-3 * 20_000)
    assert all(b - a in (dwell, dwell + 8 * dwell) for a, b in zip(ks, ks[1:])), "a pulse every dwell, a retrace between lines"
    # The reference at each pulse is the pixel's start; the stage, learned, is near it.
    for e, i in zip(events, pixels):
        assert e["data"]["stage-raster-x-setpoint"] == pytest.approx(-2000.0 + 500.0 * i, abs=1e-6)
    errors = [e["data"]["stage-raster-x"] - e["data"]["stage-raster-x-setpoint"] for e in events]
    rms = math.sqrt(sum(x * x for x in errors) / len(errors))
    print(f"pixel error after 10 trials: {rms:.2f} nm rms")
    assert rms < 50.0, f"{rms:.1f} nm rms at the pixel pulses"


def test_the_walking_piezo_steps_over_zenoh_as_over_iceoryx2(daemon, RE):
    instance, endpoint = daemon
    for how in ({}, {"transport": "zenoh", "endpoint": endpoint}):
        walker = _connected(RE, WalkingPiezo(instance, name="walker", **how))
        try:
            events = _events(RE, rel_scan([], walker.position, -500.0, 500.0, 3))["primary"]
            assert len(events) == 3, how
            got = [e["data"]["walker-position"] for e in events]
            assert max(got) - min(got) == pytest.approx(1000.0, abs=40.0), (how, got)
            # Each set completed on target (the daemon's flag, which the
            # status waits for). Read after it, the position held on
            # feedback alone wanders about the window (and its flag with it:
            # a sample outside restarts the settling), more on a loaded host.
            errors = [e["data"]["walker-position-reference"] - y for e, y in zip(events, got)]
            assert all(abs(x) <= 50.0 for x in errors), (how, errors)
        finally:
            with piezod.connect(instance, **how) as c:
                c.set_velocity(10.0)  # ramping again, as the other tests expect it
            walker.link.close()


def test_a_fault_during_a_move_fails_its_status(start_piezod, RE):
    fault = '\n[sim.fault]\nkind = "encoder-jump"\nat_s = 8.0\njump_nm = 20000.0\n'
    with start_piezod("bluesky-fault", "walking-piezo-dvrc.toml", fault) as instance:
        walker = _connected(RE, WalkingPiezo(instance, name="walker"))
        try:
            assert walker.link.status["state_name"] == "active"
            start = walker.link.axis(0).r_nm
            with pytest.raises(FailedStatus) as failed:
                RE(bps.mv(walker.position, start + 300_000.0))  # 30 s at 10 µm/s: the fault comes first
            assert isinstance(failed.value.__cause__, Fault), repr(failed.value)
            assert "encoder jumped" in str(failed.value.__cause__)
        finally:
            walker.link.close()


def test_the_example_script_scans_and_flies(nanopositioner_stage):
    example = pathlib.Path(__file__).resolve().parents[2] / "examples" / "python" / "bluesky_scan.py"
    done = subprocess.run([sys.executable, str(example), "--instance", nanopositioner_stage.link.instance],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "raster: 64 pixel pulses of 64" in done.stdout, done.stdout
