#!/usr/bin/env bash
# gcs-bridge side by side with mavlink-router, same harness, same traffic, in one run:
# added latency p50/p99/p99.9 and CPU per 10k frames at a radio's rates (50 and 500 frames/s),
# throughput and CPU per 10k frames at the maximum rate; a table and JSON.
#   tests/bench/bridge_vs_router.sh                       # 3 runs, JSON to target/bench-bridge.json
#   tests/bench/bridge_vs_router.sh --baseline OLD/gcs-bridge   # before/after in the same runs
#   ROUTER=/path/to/mavlink-routerd tests/bench/bridge_vs_router.sh
# mavlink-routerd defaults to ../shared/tools/mavlink-routerd beside the repository; without it
# the bench says so and measures the bridge alone.
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$repo"
cargo build --release -p gcs-bridge
args=(--json "$repo/target/bench-bridge.json")
if [[ -n "${ROUTER:-}" ]]; then args+=(--router "$ROUTER"); fi
exec target/release/bench "${args[@]}" "$@"
