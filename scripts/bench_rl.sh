#!/usr/bin/env bash
# RLlib's env-runner throughput beside SB3's (train/bench_rl.py): SB3 in .venv, RLlib in
# .venv-rllib (scripts/setup_rllib.sh), then the table. Writes results/bench_rl_*.json.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m train.bench_rl sb3 --out results/bench_rl_sb3.json "$@"
PYTHONPATH=. .venv-rllib/bin/python -m train.bench_rl rllib --out results/bench_rl_rllib.json "$@"
.venv/bin/python -m train.bench_rl table results/bench_rl_sb3.json results/bench_rl_rllib.json
