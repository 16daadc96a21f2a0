#!/usr/bin/env bash
# The equivalent of deploy/piezod.service as a one-off transient unit, for a
# trial run without installing anything: `sudo deploy/systemd-run.sh CONFIG`.
# Follow it with `journalctl -fu piezod-trial`; stop it with
# `systemctl stop piezod-trial` (a safe stop: outputs ramped, exit 0).
set -euo pipefail
config=$(realpath "${1:?usage: systemd-run.sh CONFIG [CPU]}")
cpu=${2:-3}
exec systemd-run --unit=piezod-trial \
    --property=Type=notify --property=NotifyAccess=main --property=WatchdogSec=2s \
    --property=LimitRTPRIO=99 --property=LimitMEMLOCK=infinity \
    --property="AmbientCapabilities=CAP_SYS_NICE CAP_IPC_LOCK" \
    --property="CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK" \
    --property=CPUAffinity="$cpu" --property=RemoveIPC=no \
    --property=NoNewPrivileges=yes --property=ProtectSystem=strict --property=ProtectHome=yes \
    --uid="${PIEZOD_USER:-piezod}" \
    /usr/local/bin/piezod run --config "$config" --require-rt
