"""Watch and steer a running piezod from Python, with the `piezod` package
(`pip install ./python`).

    python piezod_client.py --instance walking-piezo --seconds 3 --velocity-um-s 12
    python piezod_client.py --instance walking-piezo --zenoh tcp/10.0.0.2:7447 …

Prints the rms tracking error over `--seconds` of telemetry and asks for a
new ramp velocity; exits non-zero when no telemetry came, a sample was
lost, or the request was refused.
"""

import argparse
import sys

import piezod


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--instance", default="walking-piezo")
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--velocity-um-s", type=float, default=12.0)
    p.add_argument("--zenoh", metavar="ENDPOINT", help="through the piezod-bridge at ENDPOINT")
    a = p.parse_args()
    transport = dict(transport="zenoh", endpoint=a.zenoh) if a.zenoh else {}
    with piezod.connect(a.instance, **transport) as stage:
        rows = stage.telemetry(a.seconds)
        lost = int((rows["k"][-1] - rows["k"][0] + 1) - len(rows)) if len(rows) else 0
        rms = float((rows["e_nm"] ** 2).mean() ** 0.5) if len(rows) else float("nan")
        print(f"telemetry: {len(rows)} samples, rms error {rms:.2f} nm, {lost} lost")
        try:
            print(f"set velocity {a.velocity_um_s} µm/s: {stage.set_velocity(a.velocity_um_s)}")
        except piezod.Rejected as e:
            print(f"set velocity {a.velocity_um_s} µm/s: {e}")
            return 1
    return 0 if len(rows) and lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
