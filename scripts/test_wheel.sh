#!/usr/bin/env bash
# Packaging check: build the abi3 wheel (one wheel for every CPython from 3.11) with maturin,
# install it into a clean virtualenv (.venv-wheel), and run `diffsim simulate` and the
# bundled problems and models from it in a directory outside the checkout.
# Needs the dev set-up (maturin). The wheel is left in dist/.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
. .venv/bin/activate
rm -rf dist
echo "== wheel: maturin build --release"
maturin build --release --quiet -o dist 2>&1 | grep -v '^\s*$' | tail -n 3
wheel=$(ls dist/diffsim_env-*-cp311-abi3-*.whl)
echo "   $wheel"
deactivate
echo "== wheel: install into a clean virtualenv"
"${PYTHON:-python3}" -m venv --clear .venv-wheel
.venv-wheel/bin/python -m pip install -q --progress-bar off "$wheel"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work"
echo "== wheel: diffsim simulate in $work"
"$root/.venv-wheel/bin/diffsim" simulate --problem figure_eight --output wheel_check --quiet
for f in visualize/wheel_check.pdf visualize/wheel_check.html results/wheel_check.csv results/wheel_check.json; do
    [ -s "$f" ] || { echo "wheel: $f missing" >&2; exit 1; }
done
"$root/.venv-wheel/bin/python" - "$root" <<'PY'
import json
import sys
from pathlib import Path

import diffsim_env
import gymnasium as gym

root = Path(sys.argv[1]).resolve()
pkg = Path(diffsim_env.__file__).resolve()
assert pkg.parent != root / "diffsim_env", f"imported from the checkout: {pkg}"
assert "site-packages" in pkg.parts, pkg
assert diffsim_env._core.__file__.endswith(".abi3.so"), diffsim_env._core.__file__
problems = diffsim_env.bundled_problems()
assert {"empty", "random_tracks", "figure_eight"} <= set(problems), problems
models = diffsim_env.bundled_models()
assert {"ppo_gains", "ppo_residual", "sac_wheels"} <= set(models), models
for m in models:
    p = diffsim_env.model_path(m)
    assert p.is_file() and (p.parent / "config.yaml").is_file(), p
m = json.loads(Path("results/wheel_check.json").read_text())
assert m["metrics"]["ticks"] > 0, m["metrics"]
env = gym.make("diffsim_env:DiffDriveGains-v0", problem="random_tracks")
env.reset(seed=0)
env.step(env.action_space.sample())
print(f"   installed {pkg.parent}: {len(problems)} problems, {len(models)} models, simulate ok")
PY
echo "== wheel: ok"
