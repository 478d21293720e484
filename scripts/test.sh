#!/usr/bin/env bash
# Every check and test, set-up included: Rust formatting, lints and tests; Python lints; the
# documentation site (mkdocs, strict); the pytest suite (environments, CLI outputs, training,
# tuning with SQLite and PostgreSQL, the MeshCat page in Chromium, torchrl, rl-zoo3, every code
# block of the README and the docs); the abi3 wheel in a clean virtualenv;
# Ray RLlib in its own virtualenv.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== set-up"
bash scripts/setup.sh dev
. .venv/bin/activate
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "== installing chromium (for the MeshCat page test)"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
        || echo "could not install chromium; the browser test will skip"
fi

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy"
cargo clippy --all-targets -- -D warnings
cargo clippy --all-targets --features python -- -D warnings
echo "== cargo test"
cargo test --all-targets
cargo test --doc
echo "== ruff"
ruff check diffsim_env tests train scripts
ruff format --check diffsim_env tests train scripts
bash -n scripts/*.sh
echo "== docs site (warnings and broken internal links or anchors are errors)"
NO_MKDOCS_2_WARNING=1 mkdocs build --strict --quiet -d site
echo "== pytest"
if [ "$(id -u)" = 0 ] && { ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1 || command -v apt-get >/dev/null; }; then
    # A throwaway PostgreSQL server for the shared-study tuning test.
    bash scripts/with_postgres.sh python -m pytest -q
else
    python -m pytest -q
fi
echo "== wheel"
bash scripts/test_wheel.sh
echo "== rllib (its own virtualenv: RLlib pins gymnasium 1.2)"
bash scripts/setup_rllib.sh dist/diffsim_env-*-cp311-abi3-*.whl
DIFFSIM_RLLIB=1 .venv-rllib/bin/python -m pytest -q -p no:cacheprovider tests/rllib
echo "all tests passed"
