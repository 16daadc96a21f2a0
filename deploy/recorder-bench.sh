#!/usr/bin/env bash
# deploy/recorder-bench.sh SECONDS: the data recorder's figures. piezod at
# 20 kHz with the three-axis profile (in simulation); first SECONDS without
# a recording, then SECONDS of 16 signals to MCAP with zstd, then SECONDS
# uncompressed. Prints, per phase, the median and worst of the daemon's
# per-second wake-up p99, and per recording its rows, lost rows, bytes per
# row and the tool's CPU time. Exit 1 if a recording lost anything.
#
# Uses target/release/{piezod,piezoctl} (built if missing); PIEZOD and
# PIEZOCTL override. A simulation on this host: the figures are this host's
# scheduling, not a PREEMPT_RT target's.
set -euo pipefail

seconds=${1:?usage: deploy/recorder-bench.sh SECONDS}
cd "$(dirname "$0")/.."
piezod=${PIEZOD:-target/release/piezod}
piezoctl=${PIEZOCTL:-target/release/piezoctl}
[ -x "$piezod" ] && [ -x "$piezoctl" ] || cargo build --release --locked -p piezod -p piezoctl

work=$(mktemp -d)
instance="recbench-$$"
sed "s/^instance = .*/instance = \"$instance\"/" deploy/nanopositioner-3axis.toml > "$work/bench.toml"
# Long enough for the three phases however slowly the per-second status
# reads run (each takes a second and a bit); ended by the trap below.
"$piezod" run --config "$work/bench.toml" --duration $((5 * seconds + 120)) > /dev/null 2>&1 &
daemon=$!
trap 'kill "$daemon" 2>/dev/null || true; rm -rf "$work"' EXIT
for _ in $(seq 200); do "$piezoctl" status --instance "$instance" > /dev/null 2>&1 && break; sleep 0.1; done
# Past the identifications (three axes in turn, ~15 s): learning, steady.
sleep 20

# The daemon's wake-up p99 of each second, for $1 seconds, into file $2.
watch_p99() {
    for _ in $(seq "$1"); do
        "$piezoctl" status --instance "$instance" --json | sed -n 's/.*wake p99 \([0-9.]*\) µs.*/\1/p' >> "$2"
        sleep 1
    done
}
summary() { # median and max of a file of numbers
    sort -g "$1" | awk '{ v[NR] = $1 } END { printf "median %.1f µs, worst %.1f µs (%d s)", v[int((NR + 1) / 2)], v[NR], NR }'
}

signals="e_nm,y_nm,r_nm,u_v,ff_v,state"
watch_p99 "$seconds" "$work/p99-baseline"
echo "without a recording: wake p99 $(summary "$work/p99-baseline")"
failed=0
for mode in zstd none; do
    flag=""
    [ "$mode" = none ] && flag="--no-compression"
    watch_p99 "$seconds" "$work/p99-$mode" &
    watcher=$!
    # shellcheck disable=SC2086 # $flag is one word or none
    "$piezoctl" record --instance "$instance" --duration "$seconds" --signals "$signals" $flag \
        --out "$work/bench-$mode.mcap" > "$work/report-$mode.json" || failed=1
    wait "$watcher"
    python3 - "$work/report-$mode.json" "$mode" "$(summary "$work/p99-$mode")" <<'EOF'
import json, sys
r = json.loads(open(sys.argv[1]).read().splitlines()[-1])
n = len(r["signals"])
print(f"{sys.argv[2]:>4}: {r['rows']} rows of {n} signals, lost {r['lost']}, "
      f"{r['bytes'] / max(r['rows'], 1):.1f} B/row ({r['bytes'] / max(r['rows'] * n, 1):.2f} B/value), "
      f"tool CPU {r['cpu_s']:.1f} s ({100 * r['cpu_s'] / max(r['duration_s'], 1e-9):.0f} % of one core); "
      f"wake p99 {sys.argv[3]}")
EOF
done
exit "$failed"
