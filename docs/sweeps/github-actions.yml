# A Kestrel sweep spread over a GitHub Actions matrix: 8 shards run at once, each a slice of
# the cases (`SWEEP_SHARD=K/N`, K from 0), then one job merges them. The merged summary.json is
# byte for byte the one an unsharded run writes (docs/sweeps.md).
#
# Copy to .github/workflows/sweep.yml. SHARDS must match the matrix's length.
name: robustness sweep
on:
  workflow_dispatch:
env:
  SPEC: sweeps/robustness.toml
  SHARDS: 8
jobs:
  shard:
    runs-on: ubuntu-latest
    strategy:
      fail-fast: false
      matrix:
        shard: [0, 1, 2, 3, 4, 5, 6, 7]
    env:
      SWEEP_SHARD: ${{ matrix.shard }}/8
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
      - uses: Swatinem/rust-cache@v2
      - run: cargo build --release -p sitl
      - run: target/release/sitl sweep "$SPEC" --out out/shard-${{ matrix.shard }}
      - uses: actions/upload-artifact@v4
        with:
          name: shard-${{ matrix.shard }}
          path: out/shard-${{ matrix.shard }}/cases.jsonl
  merge:
    needs: shard
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
      - uses: Swatinem/rust-cache@v2
      - run: cargo build --release -p sitl
      - uses: actions/download-artifact@v4
        with:
          path: shards
      # Each artifact is a folder holding its shard's cases.jsonl.
      - run: target/release/sitl sweep merge shards/* --out merged
      - uses: actions/upload-artifact@v4
        with:
          name: sweep
          path: merged
      - uses: mikepenz/action-junit-report@v4
        with:
          report_paths: merged/junit.xml
