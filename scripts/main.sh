#!/usr/bin/env bash
# The main job, set-up included: a full simulation of the bundled default problem; writes
# visualize/simulation_visualization.{pdf,html} and results/simulation_visualization.{csv,json}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
diffsim simulate --problem empty --output simulation_visualization "$@"
