#!/usr/bin/env bash
# Wake-up latency of piezod against cyclictest on this host, with the same
# period, priority and CPU, one after the other.
#
#   deploy/latency-bench.sh [RATE_HZ] [SECONDS] [PRIORITY] [CPU] [ROUNDS]
#
# Both report latency as cyclictest defines it: wake time minus the
# programmed absolute deadline (CLOCK_MONOTONIC, clock_nanosleep
# TIMER_ABSTIME), in 1 µs bins, quoted at the bin's upper edge. piezod runs
# with overrun_policy = "skip", as cyclictest skips missed periods. The two
# alternate ROUNDS times (SECONDS each) so a host whose noise drifts over
# minutes does not favour either; the histograms of all rounds are pooled.
# Run as root (or with CAP_SYS_NICE + CAP_IPC_LOCK) on an otherwise idle host.
set -euo pipefail
cd "$(dirname "$0")/.."
rate=${1:-4000}
secs=${2:-10}
prio=${3:-80}
cpu=${4:-$(( $(nproc) - 1 ))}
rounds=${5:-3}
period_us=$(( 1000000 / rate ))

command -v cyclictest >/dev/null || apt-get install -y rt-tests >/dev/null
cargo build --quiet --release -p piezod

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
sed -e "s/^sample_rate_hz = .*/sample_rate_hz = ${rate}.0/" \
    -e "s/^rt_priority = .*/rt_priority = ${prio}/" \
    -e "s/^# rt_cpu = .*/rt_cpu = ${cpu}/" \
    -e "s/^overrun_policy = .*/overrun_policy = \"skip\"/" \
    deploy/walking-piezo-dvrc.toml > "$work/bench.toml"

echo "host: $(uname -r), $(nproc) CPUs; period ${period_us} µs (${rate} Hz), SCHED_FIFO ${prio}, CPU ${cpu}, ${rounds} × ${secs} s each"
for r in $(seq "$rounds"); do
    cyclictest --mlockall --priority="$prio" --affinity="$cpu" --interval="$period_us" \
        --duration="${secs}s" --histogram=1000 --quiet > "$work/cyclictest-$r.txt"
    ./target/release/piezod run --config "$work/bench.toml" --duration "$secs" --json | tail -n 1 > "$work/piezod-$r.json"
done

python3 - "$work" "$rounds" <<'PY'
import json, sys, pathlib
work, rounds = pathlib.Path(sys.argv[1]), int(sys.argv[2])

def quantiles(bins, overflow, max_us):
    total = sum(bins.values()) + overflow
    out = []
    for q in (0.5, 0.99):
        seen, want = 0, q * total
        for b in sorted(bins):
            seen += bins[b]
            if seen >= want:
                out.append(b + 1)
                break
        else:
            out.append(max_us)
    return out + [max_us], total

ct_bins, ct_over, ct_max, pz_bins, pz_over, pz_max, degraded = {}, 0, 0.0, {}, 0, 0.0, set()
for r in range(1, rounds + 1):
    for line in (work / f"cyclictest-{r}.txt").read_text().splitlines():
        f = line.split()
        if len(f) >= 2 and f[0].isdigit():
            ct_bins[int(f[0])] = ct_bins.get(int(f[0]), 0) + int(f[1])
        elif line.startswith("# Histogram Overflows"):
            ct_over += int(f[3])
        elif line.startswith("# Max Latencies"):
            ct_max = max(ct_max, float(f[3]))
    s = json.loads((work / f"piezod-{r}.json").read_text())
    for b, n in s["wake_latency_histogram_us"]:
        pz_bins[b] = pz_bins.get(b, 0) + n
    pz_over += s["wake_latency_overflow"]
    pz_max = max(pz_max, s["wake_latency_max_us"])
    degraded.update(s["degraded"])

(c50, c99, cmax), cn = quantiles(ct_bins, ct_over, ct_max)
(p50, p99, pmax), pn = quantiles(pz_bins, pz_over, pz_max)
print(f"{'':12} {'samples':>9} {'p50 µs':>8} {'p99 µs':>8} {'max µs':>10} {'>1 ms':>7}")
print(f"{'cyclictest':12} {cn:>9} {c50:>8} {c99:>8} {cmax:>10.0f} {ct_over:>7}")
print(f"{'piezod':12} {pn:>9} {p50:>8} {p99:>8} {pmax:>10.0f} {pz_over:>7}")
print(f"piezod/cyclictest p99 ratio: {p99 / max(c99, 1e-9):.2f} (target ≤ 1.2)")
if degraded:
    print("piezod ran DEGRADED:", "; ".join(sorted(degraded)))
PY
