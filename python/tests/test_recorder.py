"""The data recorder's files read by an independent reader: `piezoctl
record --signals … --out F.mcap` against the live daemon, the file read
with Foxglove's Python `mcap` (chunk CRCs checked) through
`piezod.read_mcap`: every cycle once per channel, the metadata, the
trigger; and a chunk with one digit changed refused by its CRC. The
same through the bridge: piezoctl and the client over Zenoh."""

import json
import os
import pathlib
import socket
import subprocess
import tempfile

import numpy as np
import pytest

import piezod

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _piezoctl(*args):
    path = os.environ.get("PIEZOCTL_BIN", str(ROOT / "target" / "debug" / "piezoctl"))
    if not os.path.exists(path):
        pytest.skip(f"{path} is missing: cargo build -p piezoctl")
    return subprocess.run([path, *args], capture_output=True, text=True, timeout=60)


def test_a_recording_reads_back_every_cycle_once_with_its_metadata(daemon):
    instance, _ = daemon
    # The ramp's reference (10–12 µm/s, as the other tests leave it) crosses
    # a level 10 µm ahead of it in about a second: long after the recording
    # is armed, however slowly the tool starts.
    with piezod.connect(instance) as c:
        r = c.telemetry(0.1)["r_nm"]
    level = r[-1] + np.sign(r[-1] - r[0]) * 10000.0
    out = os.path.join(tempfile.mkdtemp(prefix="piezod-pytest-rec-"), "run.mcap")
    run = _piezoctl("record", "--instance", instance, "--signals", "e_nm,r_nm,v1_v,state,wake_us",
                    "--trigger", f"r_nm<>{level}", "--pre", "0.05", "--duration", "1", "--out", out)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.splitlines()[-1])
    rec = piezod.read_mcap(out)
    assert sorted(rec.groups) == ["/loop", "/x"]
    x, lp = rec.groups["/x"], rec.groups["/loop"]
    assert set(x.dtype.names) == {"t_ns", "k", "e_nm", "r_nm", "v1_v"}
    assert len(x) == len(lp) == report["rows"] == 200 + 4000, "0.05 s before the trigger, 1 s after, at 4 kHz"
    assert np.all(np.diff(x["k"]) == 1) and np.array_equal(x["k"], lp["k"])
    assert np.all(np.diff(x["t_ns"]) > 0)
    assert rec.trigger_k == report["trigger_k"] == x["k"][200]
    before, at = x["r_nm"][199], x["r_nm"][200]
    assert min(before, at) < level <= max(before, at) or at == level, "the trigger is the crossing cycle"
    assert np.all(lp["state"] == 2)
    assert rec.complete and rec.losses == []
    meta = rec.metadata["piezod.recording"]
    assert meta["signals"] == "x.e_nm,x.r_nm,x.v1_v,state,wake_us"
    assert meta["period_ns"] == "250000"
    assert rec.metadata["piezod.result"]["lost"] == "0"


def test_a_changed_digit_in_a_chunk_fails_its_crc(daemon):
    from mcap.stream_reader import CRCValidationError

    instance, _ = daemon
    out = os.path.join(tempfile.mkdtemp(prefix="piezod-pytest-rec-"), "plain.mcap")
    run = _piezoctl("record", "--instance", instance, "--signals", "e_nm", "--duration", "0.5",
                    "--no-compression", "--out", out)
    assert run.returncode == 0, run.stderr
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data = bytearray(open(out, "rb").read())
    # One digit changed in the chunk's records: the JSON stays valid, only the CRC can tell.
    end = chunk.chunk_start_offset + chunk.chunk_length
    i = end - chunk.compressed_size // 2
    while not chr(data[i]).isdigit():
        i += 1
    data[i] ^= 0x01
    open(out, "wb").write(bytes(data))
    with pytest.raises(CRCValidationError):
        piezod.read_mcap(out)


def test_the_client_records_in_memory_and_a_signal_the_stage_lacks_is_refused(daemon):
    instance, _ = daemon
    with piezod.connect(instance) as c:
        r = c.record(["e_nm", "state", "x.v2_v"], 0.5, divider=2)
        with pytest.raises(piezod.Rejected) as refused:
            c.record(["y.e_nm"], 0.1)
    assert len(r["k"]) == 1000, "0.5 s of 4 kHz, every 2nd cycle"
    assert np.all(np.diff(r["k"].astype(np.int64)) == 2) and r["lost"] == 0
    assert r["k"][0] == r["trigger_k"], "immediate: from the first armed cycle"
    assert np.all(r["state"] == 2) and np.all(np.isfinite(r["x.e_nm"]))
    assert sorted(k for k in r if "." in k or k == "state") == ["state", "x.e_nm", "x.v2_v"]
    assert refused.value.code == 7 and "no y" in refused.value.reason


def test_a_recording_through_the_bridge_is_whole_and_names_the_daemons_run(daemon):
    instance, endpoint = daemon
    out = os.path.join(tempfile.mkdtemp(prefix="piezod-pytest-rec-"), "remote.mcap")
    run = _piezoctl("--zenoh", endpoint, "record", "--instance", instance, "--signals", "e_nm,y_nm,state",
                    "--duration", "1", "--out", out)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.splitlines()[-1])
    rec = piezod.read_mcap(out)
    x = rec.groups["/x"]
    assert len(x) == report["rows"] == 4000 and np.all(np.diff(x["k"]) == 1), "1 s at 4 kHz, every cycle once"
    assert rec.complete and rec.losses == [] and report["lost"] == 0
    # The daemon's description of its run came through the bridge, and its host is the daemon's.
    assert rec.metadata["piezod.run"]["controller"] == "dvrc" and "design" in rec.metadata["piezod.run"]
    assert rec.metadata["piezod.recording"]["host"] == report["host"] == socket.gethostname()


def test_the_client_records_over_zenoh_as_over_iceoryx2(daemon):
    instance, endpoint = daemon
    with piezod.connect(instance, transport="zenoh", endpoint=endpoint) as c:
        r = c.record(["e_nm", "state"], 0.5)
        with pytest.raises(piezod.Rejected) as refused:
            c.record(["y.e_nm"], 0.1)
    assert len(r["k"]) == 2000 and r["lost"] == 0
    assert np.all(np.diff(r["k"].astype(np.int64)) == 1) and np.all(r["state"] == 2)
    assert refused.value.code == 7 and "no y" in refused.value.reason
