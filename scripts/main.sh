#!/usr/bin/env bash
# The main job: a full simulation of the bundled default problem, metrics printed.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo run --release --example run -- diffsim_env/problems/empty.yaml "${1:-0}"
