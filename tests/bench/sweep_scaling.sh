#!/usr/bin/env bash
# Cases per second of `sitl sweep` on one core and on two, and the second core's efficiency
# (rate on 2 / (2 × rate on 1)). A figure, not a test: run it on a quiet machine.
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
rate() {
    "$sitl" sweep "$spec" --shard "$shard" --jobs "$1" --out "$out/j$1" |
        sed -n 's/.* \([0-9.]*\) cases\/s.*/\1/p'
}
one=$(rate 1)
two=$(rate 2)
cmp -s "$out/j1/cases.jsonl" "$out/j2/cases.jsonl" || { echo "1 and 2 jobs gave different lines" >&2; exit 1; }
echo "$spec shard $shard: 1 job $one cases/s, 2 jobs $two cases/s"
awk -v a="$one" -v b="$two" 'BEGIN { printf "speed-up %.2f, second core efficiency %.0f %%\n", b / a, 100 * b / (2 * a) }'
