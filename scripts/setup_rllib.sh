#!/usr/bin/env bash
# Ray RLlib's own virtualenv, .venv-rllib: RLlib pins an older gymnasium (1.2 for Ray 2.61)
# than the rest of the project, so it does not go into .venv. Installs a diffsim wheel with
# the `rllib` extra (Ray RLlib, torch) and pytest. Usage: scripts/setup_rllib.sh WHEEL
# (scripts/test_wheel.sh builds one into dist/). The dependencies are installed once (a stamp
# records them); later runs only replace the diffsim wheel.
set -euo pipefail
cd "$(dirname "$0")/.."
wheel=${1:?usage: scripts/setup_rllib.sh dist/diffsim_env-...whl}
stamp=.venv-rllib/.diffsim-setup
fp=$({ cat pyproject.toml scripts/setup_rllib.sh; } | sha256sum | cut -c1-16)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$fp" ] && [ -x .venv-rllib/bin/python ]; then
    .venv-rllib/bin/python -m pip install -q --no-deps --force-reinstall "$wheel"
    exit 0
fi
start=$SECONDS
echo "== rllib: creating .venv-rllib with ${wheel##*/}[rllib] (Ray RLlib and torch: about 2 minutes the first time)"
"${PYTHON:-python3}" -m venv --clear .venv-rllib
.venv-rllib/bin/python -m pip install -q --upgrade pip
.venv-rllib/bin/python -m pip install -q --progress-bar off "${wheel}[rllib]" "pytest>=8"
echo "$fp" >"$stamp"
echo "== rllib: set up in $((SECONDS - start)) s ($(.venv-rllib/bin/python -c 'import ray, gymnasium; print("ray", ray.__version__, "gymnasium", gymnasium.__version__)'))"
