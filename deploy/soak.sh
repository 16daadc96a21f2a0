#!/usr/bin/env bash
# deploy/soak.sh MINUTES: piezod at 20 kHz (the nanopositioner profile, in
# simulation) for MINUTES, with a recorder attached and tools coming and
# going the whole time. Every 30 s it prints the daemon's RSS, open file
# descriptors and threads, and the sequence gaps and lost samples of a 10 s
# record; at the end the extremes. A leak shows as a rising RSS, fd or
# thread count; a lost batch as a gap. Exit 1 if any gap or loss was seen,
# the daemon died, or RSS grew by more than 10 %.
#
# Uses target/release/{piezod,piezoctl} (built if missing); PIEZOD and
# PIEZOCTL override. Like every simulation run this proves the daemon's
# resource behaviour, not hardware timing.
set -euo pipefail

minutes=${1:?usage: deploy/soak.sh MINUTES}
cd "$(dirname "$0")/.."
piezod=${PIEZOD:-target/release/piezod}
piezoctl=${PIEZOCTL:-target/release/piezoctl}
[ -x "$piezod" ] && [ -x "$piezoctl" ] || cargo build --release --locked -p piezod -p piezoctl

work=$(mktemp -d)
instance="soak-$$"
sed "s/^instance = .*/instance = \"$instance\"/" deploy/nanopositioner-iic.toml > "$work/soak.toml"
# Room for the last round of tools (≈ 40 s) after the last full minute.
duration_s=$((minutes * 60 + 90))
"$piezod" run --config "$work/soak.toml" --duration "$duration_s" --json > "$work/report.json" 2> "$work/daemon.log" &
daemon=$!
trap 'kill "$daemon" 2>/dev/null || true; [ -n "${KEEP_SOAK:-}" ] || rm -rf "$work"' EXIT

for _ in $(seq 100); do "$piezoctl" status --instance "$instance" > /dev/null 2>&1 && break; sleep 0.1; done

sample() { # field of /proc/$daemon/status, in the unit it has
    awk -v k="$1:" '$1 == k { print $2 }' "/proc/$daemon/status"
}

printf '%8s %10s %5s %8s %6s %6s\n' "t_s" "rss_kib" "fds" "threads" "gaps" "lost"
start=$(date +%s)
end=$((start + minutes * 60))
rss0="" rss_max=0 fds_min=99999 fds_max=0 thr_min=99999 thr_max=0 gaps=0 lost=0 rows=0
while [ "$(date +%s)" -lt "$end" ]; do
    kill -0 "$daemon" 2>/dev/null || { echo "soak: the daemon died"; exit 1; }
    # Tool churn while the recorder runs: statuses, a request, a scope killed hard.
    "$piezoctl" scope --instance "$instance" > /dev/null 2>&1 &
    scope=$!
    "$piezoctl" record --instance "$instance" --duration 10 > /dev/null 2>&1 &
    recorder=$!
    for _ in $(seq 20); do "$piezoctl" status --instance "$instance" > /dev/null 2>&1 || true; sleep 0.4; done
    "$piezoctl" set --instance "$instance" iic-learning on > /dev/null 2>&1 || true
    kill -9 "$scope" 2>/dev/null || true
    wait "$scope" "$recorder" 2>/dev/null || true
    record=$("$piezoctl" record --instance "$instance" --duration 10 2>/dev/null || echo '{}')
    g=$(printf '%s' "$record" | python3 -c 'import json,sys; print(json.load(sys.stdin).get("sequence_gaps", -1))')
    l=$(printf '%s' "$record" | python3 -c 'import json,sys; print(json.load(sys.stdin).get("lost_samples", -1))')
    kill -0 "$daemon" 2>/dev/null || { echo "soak: the daemon died"; exit 1; }
    rss=$(sample VmRSS); thr=$(sample Threads); fds=$(ls "/proc/$daemon/fd" | wc -l)
    t=$(( $(date +%s) - start ))
    printf '%8d %10d %5d %8d %6d %6d\n' "$t" "$rss" "$fds" "$thr" "$g" "$l"
    rows=$((rows + 1))
    [ -n "$rss0" ] || rss0=$rss
    [ "$rss" -gt "$rss_max" ] && rss_max=$rss
    [ "$fds" -lt "$fds_min" ] && fds_min=$fds; [ "$fds" -gt "$fds_max" ] && fds_max=$fds
    [ "$thr" -lt "$thr_min" ] && thr_min=$thr; [ "$thr" -gt "$thr_max" ] && thr_max=$thr
    if [ "$g" -ne 0 ] || [ "$l" -ne 0 ]; then gaps=$((gaps + (g < 0 ? 1 : g))); lost=$((lost + (l < 0 ? 0 : l))); fi
    sleep 5
done
kill -TERM "$daemon"
wait "$daemon" || true
trap '[ -n "${KEEP_SOAK:-}" ] || rm -rf "$work"' EXIT
echo "soak: $minutes min, $rows samples; RSS $rss0 → $rss_max KiB (max), fds $fds_min–$fds_max, threads $thr_min–$thr_max; gaps $gaps, lost samples $lost"
python3 - "$work/report.json" <<'EOF'
import json, sys
r = json.loads(open(sys.argv[1]).read().splitlines()[-1])
print(f"daemon: {r['cycles']} cycles, final state {r['final_state']}, fault {r['fault']}, RT allocations {r['rt_heap_allocations']}, "
      f"telemetry dropped {r['telemetry_dropped']}, subscriber lost batches {r['subscriber_lost_batches']}, "
      f"wake p99 {r['wake_latency_p99_us']:.0f} µs, IIC {r['iic_state']} after {r['iic_iterations']} iterations")
EOF
grow=$(( rss_max * 100 / rss0 ))
[ "$gaps" -eq 0 ] && [ "$lost" -eq 0 ] && [ "$grow" -le 110 ]
