#!/usr/bin/env bash
# Set-up from a fresh clone: a virtualenv in .venv with the package built from source
# (maturin compiles the Rust extension). Usage: scripts/setup.sh [EXTRAS], e.g. "dev".
#
# Work already done is skipped: a stamp in .venv records the extras installed and a
# fingerprint of what the install depends on (pyproject.toml, Cargo.toml, Cargo.lock, the
# Rust sources); while it matches, nothing runs (the Python sources are an editable install).
# The first build prints what it is doing every 10 s instead of staying silent.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
stamp=.venv/.diffsim-setup

fingerprint() {
    { cat pyproject.toml Cargo.toml Cargo.lock; find src -name '*.rs' -print0 | sort -z | xargs -0 cat; } \
        | sha256sum | cut -c1-16
}

fp=$(fingerprint)
if [ -f "$stamp" ] && [ -x .venv/bin/python ]; then
    read -r done_fp done_extras <"$stamp" || true
    if [ "$done_fp" = "$fp" ] && { [ -z "$extras" ] || [ "$extras" = "${done_extras:-}" ]; }; then
        exit 0 # up to date
    fi
fi

# Run "$@" with its output in a log; every 10 s print the elapsed time and the latest step
# (pip's "Collecting ..." or cargo's "Compiling ..."); on failure print the log's end.
with_progress() {
    local label=$1
    shift
    local log
    log=$(mktemp)
    "$@" >"$log" 2>&1 &
    local pid=$! t0=$SECONDS next=10 t
    while kill -0 "$pid" 2>/dev/null; do
        sleep 1
        t=$((SECONDS - t0))
        if [ "$t" -ge "$next" ]; then
            next=$((t - t % 10 + 10))
            local last
            last=$(grep -aoE '(Collecting|Downloading|Compiling|Building|Installing collected|Successfully built) [^ ]+( v?[0-9][^ ]*)?' "$log" | tail -n 1 || true)
            echo "   ${label}: ${t} s${last:+ (${last})}"
        fi
    done
    if ! wait "$pid"; then
        tail -n 60 "$log"
        rm -f "$log"
        echo "setup: ${label} failed" >&2
        return 1
    fi
    rm -f "$log"
}

start=$SECONDS
if [ ! -x .venv/bin/python ]; then
    echo "== setup: creating .venv"
    "${PYTHON:-python3}" -m venv .venv
fi
. .venv/bin/activate
echo "== setup: installing diffsim-env${extras:+[$extras]} into .venv (the first time this builds the Rust extension and downloads the dependencies: a few minutes)"
with_progress "pip" python -m pip install --upgrade pip
# An extension built by an older set-up (before the abi3 build) would shadow the new one.
rm -f diffsim_env/_core.cpython-*.so
if [ -n "$extras" ]; then
    with_progress "install" python -m pip install -v --progress-bar off -e ".[$extras]"
else
    with_progress "install" python -m pip install -v --progress-bar off -e .
fi
echo "$fp $extras" >"$stamp"
echo "== setup: done in $((SECONDS - start)) s"
