#!/usr/bin/env bash
# Cases per second of `sitl sweep` on one core and on two, and the second core's efficiency
# (rate on 2 / (2 × rate on 1)), with the CPU time per case of each (on a machine other work
# shares, the CPU per case says whether the work itself scales: equal on 1 and 2 jobs, it does;
# the wall-clock rate then depends on the cores the machine gives). A figure, not a test: run it
# on a quiet machine.
#
#   tests/bench/sweep_scaling.sh [SPEC] [SHARD]
#
# Default: shard 0/10 of sweeps/robustness.toml (600 cases of the 12 s roll step on sensors).
set -euo pipefail
cd "$(dirname "$0")/../.."
spec=${1:-sweeps/robustness.toml}
shard=${2:-0/10}
sitl=${KESTREL_BIN_DIR:-target/release}/sitl
[ -x "$sitl" ] || cargo build --release -p sitl
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# Prints "CASES_PER_S CPU_MS_PER_CASE" for `--jobs $1`.
rate() {
    local TIMEFORMAT='%U %S' cpu
    cpu=$( { time "$sitl" sweep "$spec" --shard "$shard" --jobs "$1" --out "$out/j$1" \
        >"$out/stdout$1" 2>/dev/null; } 2>&1 )
    awk -v cpu="$cpu" '/cases\/s/ {
        split(cpu, t, " ")
        for (i = 1; i <= NF; i++) if ($i == "cases/s;") r = $(i - 1)
        printf "%s %.1f\n", r, 1000 * (t[1] + t[2]) / $1 }' "$out/stdout$1"
}
read -r one cpu1 < <(rate 1)
read -r two cpu2 < <(rate 2)
cmp -s "$out/j1/cases.jsonl" "$out/j2/cases.jsonl" || { echo "1 and 2 jobs gave different lines" >&2; exit 1; }
echo "$spec shard $shard: 1 job $one cases/s ($cpu1 ms CPU per case), 2 jobs $two cases/s ($cpu2 ms CPU per case)"
awk -v a="$one" -v b="$two" 'BEGIN { printf "speed-up %.2f, second core efficiency %.0f %%\n", b / a, 100 * b / (2 * a) }'
uptime | sed 's/.*load/load/'
