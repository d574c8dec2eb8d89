#!/usr/bin/env bash
# Start a throw-away PostgreSQL server for the `postgres` tests and print the line that points them
# at it. Usage (from .ci/run or a shell):
#     eval "$(.ci/postgres.sh)"        # exports DOGGER_TEST_POSTGRES_URL (and DOGGER_TEST_POSTGRES_DIR)
# Installs PostgreSQL from the Debian packages when it is missing (needs root for that). The server
# listens on 127.0.0.1 only, on a free port, with trust authentication, and keeps its data and its
# socket in a fresh temp directory. Stop it with:
#     pg_ctl -D "$DOGGER_TEST_POSTGRES_DIR/data" stop      (as the user printed on stderr)
# Everything but the export lines goes to stderr.
set -euo pipefail

log() { echo "postgres.sh: $*" >&2; }

find_bindir() {
  local d
  for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V -r); do
    if [ -x "$d/initdb" ] && [ -x "$d/pg_ctl" ]; then echo "$d"; return 0; fi
  done
  if command -v initdb >/dev/null 2>&1 && command -v pg_ctl >/dev/null 2>&1; then
    dirname "$(command -v initdb)"; return 0
  fi
  return 1
}

BIN=$(find_bindir || true)
if [ -z "$BIN" ]; then
  if [ "$(id -u)" -ne 0 ]; then
    log "PostgreSQL is not installed and this is not root: cannot apt-get install postgresql"; exit 1
  fi
  log "installing postgresql from the Debian packages"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq postgresql >&2
  BIN=$(find_bindir) || { log "postgresql installed but initdb/pg_ctl not found"; exit 1; }
fi

# The server refuses to run as root: run it as `postgres` when we are root.
if [ "$(id -u)" -eq 0 ]; then
  id postgres >/dev/null 2>&1 || useradd --system --no-create-home --shell /usr/sbin/nologin postgres
  RUN_AS=(runuser -u postgres --)
  DB_USER=postgres
else
  RUN_AS=()
  DB_USER=$(id -un)
fi

DIR=$(mktemp -d "${TMPDIR:-/tmp}/dogger-pg.XXXXXX")
chmod 755 "$DIR"
[ "$(id -u)" -eq 0 ] && chown postgres "$DIR"

PORT=$(python3 - <<'PY'
import socket
s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1]); s.close()
PY
)

"${RUN_AS[@]}" "$BIN/initdb" -D "$DIR/data" -U "$DB_USER" -A trust -E UTF8 >"$DIR/initdb.log" 2>&1 \
  || { cat "$DIR/initdb.log" >&2; exit 1; }
"${RUN_AS[@]}" "$BIN/pg_ctl" -D "$DIR/data" -l "$DIR/server.log" -w -t 60 \
  -o "-c listen_addresses=127.0.0.1 -p $PORT -k $DIR -c max_connections=200 -c fsync=off" start >&2 \
  || { cat "$DIR/server.log" >&2; exit 1; }
"${RUN_AS[@]}" "$BIN/createdb" -h 127.0.0.1 -p "$PORT" -U "$DB_USER" dogger_test >&2

log "server on 127.0.0.1:$PORT, data in $DIR/data; stop: ${RUN_AS[*]} $BIN/pg_ctl -D $DIR/data stop"
echo "export DOGGER_TEST_POSTGRES_URL=postgresql+psycopg2://$DB_USER@127.0.0.1:$PORT/dogger_test"
echo "export DOGGER_TEST_POSTGRES_DIR=$DIR"
# the command that stops this server (.ci/run runs it on exit)
printf 'export DOGGER_TEST_POSTGRES_STOP=%q\n' "${RUN_AS[*]} $BIN/pg_ctl -D $DIR/data -m fast -w stop"
