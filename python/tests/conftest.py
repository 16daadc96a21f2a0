"""A live simulated piezod (the walking-piezo profile, 4 kHz) and a
piezod-bridge in front of it on loopback, for the tests of both transports.
The binaries come from `cargo build -p piezod -p piezod-bridge`
(target/debug, or $PIEZOD_BIN and $PIEZOD_BRIDGE_BIN)."""

import contextlib
import os
import pathlib
import re
import socket
import subprocess
import tempfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _binary(env: str, name: str) -> str:
    path = os.environ.get(env, str(ROOT / "target" / "debug" / name))
    if not os.path.exists(path):
        pytest.skip(f"{path} is missing: cargo build -p piezod -p piezod-bridge")
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _state(instance: str, **how) -> str:
    """The instance's state name."""
    import piezod

    with piezod.connect(instance, **how) as c:
        return c.status(timeout=5.0)["state_name"]


def _ready(directory: str, name: str):
    """A notify socket a process is started with (`piezod.notify`)."""
    from piezod.notify import ReadySocket

    return ReadySocket(os.path.join(directory, f"{name}.notify"))


@pytest.fixture(scope="session")
def daemon():
    """(instance, zenoh endpoint) of a piezod running for the whole session."""
    runtime = tempfile.mkdtemp(prefix="piezod-pytest-")
    os.environ["PIEZOD_RUNTIME_DIR"] = runtime
    instance = f"pytest-{os.getpid()}"
    profile = pathlib.Path(runtime) / "profile.toml"
    text = (ROOT / "deploy" / "walking-piezo-dvrc.toml").read_text()
    text = re.sub(r'(?m)^instance = .*$', f'instance = "{instance}"', text)
    profile.write_text(f'{text}\n[blackbox]\ndir = "{runtime}/dumps"\n')
    daemon_ready, bridge_ready = _ready(runtime, "piezod"), _ready(runtime, "bridge")
    piezod = subprocess.Popen(
        [_binary("PIEZOD_BIN", "piezod"), "run", "--config", str(profile), "--duration", "600"],
        env=daemon_ready.env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bridge = subprocess.Popen(
        [_binary("PIEZOD_BRIDGE_BIN", "piezod-bridge"), "--listen", endpoint, "--multicast", "off",
         "--steer", "unauthenticated", "--instance", instance],
        env=bridge_ready.env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    # Until the loop runs and the bridge serves it (a loaded host takes
    # seconds to start either), then asked once each.
    try:
        daemon_ready.wait("piezod")
        bridge_ready.wait("the bridge")
        assert _state(instance) == "active"
        assert _state(instance, transport="zenoh", endpoint=endpoint) == "active"
        yield instance, endpoint
    finally:  # also when they never came up: nothing outlives the tests
        for p in (bridge, piezod):
            p.terminate()
            p.wait(timeout=10)


@pytest.fixture(scope="session")
def authenticating(daemon):
    """(instance, credentials directory) of a second bridge in front of the
    same daemon that authenticates its peers (deploy/zenoh/make-credentials.sh:
    operator alice, viewer bob) and steers for operators only."""
    instance, _ = daemon
    creds = pathlib.Path(tempfile.mkdtemp(prefix="piezod-pytest-zenoh-"))
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    subprocess.run(
        [str(ROOT / "deploy" / "zenoh" / "make-credentials.sh"), str(creds), endpoint, "operator:alice", "viewer:bob"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    ready = _ready(str(creds), "bridge")
    bridge = subprocess.Popen(
        [_binary("PIEZOD_BRIDGE_BIN", "piezod-bridge"), "--zenoh-config", str(creds / "bridge.json5"),
         "--steer", "authenticated", "--operators", str(creds / "operators"), "--instance", instance],
        env=ready.env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    viewer = str(creds / "bob.json5")
    try:
        ready.wait("the authenticating bridge")
        assert _state(instance, transport="zenoh", zenoh_config=viewer) == "active"
        yield instance, creds
    finally:  # also when it never attached: no bridge outlives the tests
        bridge.terminate()
        bridge.wait(timeout=10)


@contextlib.contextmanager
def _serving(args, name: str, what: str):
    """`args` started with a notify socket named `name`, until the block
    ends; the block starts once it says it serves."""
    ready = _ready(os.environ["PIEZOD_RUNTIME_DIR"], name)
    process = subprocess.Popen(args, env=ready.env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        ready.wait(what)
        yield
    finally:  # also when it never came up: nothing outlives the tests
        process.terminate()
        process.wait(timeout=10)


@contextlib.contextmanager
def running_piezod(name: str, profile: str, extra: str = ""):
    """A piezod of `deploy/<profile>` (its instance `pytest-<name>-<pid>`,
    `extra` appended to the profile) in the session's runtime directory,
    until the block ends; yields the instance."""
    instance = f"pytest-{name}-{os.getpid()}"
    path = pathlib.Path(os.environ["PIEZOD_RUNTIME_DIR"]) / f"{name}.toml"
    text = (ROOT / "deploy" / profile).read_text()
    path.write_text(re.sub(r'(?m)^instance = .*$', f'instance = "{instance}"', text) + extra)
    args = [_binary("PIEZOD_BIN", "piezod"), "run", "--config", str(path), "--duration", "600"]
    with _serving(args, name, f"the {name} piezod"):
        yield instance


@contextlib.contextmanager
def running_bridge(instance: str):
    """A piezod-bridge in front of `instance` on a free loopback port, steering
    unauthenticated, until the block ends; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    args = [_binary("PIEZOD_BRIDGE_BIN", "piezod-bridge"), "--listen", endpoint, "--multicast", "off",
            "--steer", "unauthenticated", "--instance", instance]
    with _serving(args, f"bridge-{instance}", f"the bridge of {instance}"):
        yield endpoint


@pytest.fixture(scope="session")
def start_piezod(daemon):
    """`running_piezod`, for a test's own daemons (in the session's runtime directory)."""
    return running_piezod


@pytest.fixture(scope="session")
def start_bridge(daemon):
    """`running_bridge`, for a test's own daemons."""
    return running_bridge


@pytest.fixture(scope="session")
def nanopositioner(daemon):
    """The instance of a second piezod, the simulated nanopositioner (IIC
    at 20 kHz), in the same runtime directory, for the wave tables."""
    with running_piezod("iic", "nanopositioner-iic.toml") as instance:
        yield instance
