#!/usr/bin/env bash
# Run a command with a throwaway PostgreSQL server on 127.0.0.1 (for the shared-study tuning
# test): installs Debian's postgresql if it is missing (needs root), starts a cluster in a
# temporary directory, exports DIFFSIM_TEST_POSTGRES_URL, runs "$@", and stops the server.
set -euo pipefail
if ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null
fi
bin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)
port=${DIFFSIM_PG_PORT:-55432}
data=$(mktemp -d /tmp/diffsim-pg.XXXXXX)
chown postgres "$data"
as_pg() { su postgres -s /bin/sh -c "$*"; }
as_pg "$bin/initdb -D $data -A trust -U postgres" >/dev/null
as_pg "$bin/pg_ctl -D $data -l $data/server.log -w -o '-p $port -k $data -c listen_addresses=127.0.0.1' start" >/dev/null
stop() { as_pg "$bin/pg_ctl -D $data -m fast -w stop" >/dev/null 2>&1 || true; rm -rf "$data"; }
trap stop EXIT
as_pg "$bin/createdb -h 127.0.0.1 -p $port -U postgres diffsim"
export DIFFSIM_TEST_POSTGRES_URL="postgresql+psycopg2://postgres@127.0.0.1:$port/diffsim"
echo "PostgreSQL $("$bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$port"
"$@"
