#!/usr/bin/env bash
# A throw-away PostgreSQL server on 127.0.0.1, for tests/test_shared_storage.py and for trying
# shared Optuna storage (bo.storage: postgresql+psycopg://...) by hand:
#
#   tools/postgres_server.sh start    install (apt-get, once), initdb and start the server
#   tools/postgres_server.sh url      the storage URL to put in bo.storage
#   tools/postgres_server.sh stop     stop it (pg_ctl stop -m fast) and remove its data
#
# PostgreSQL refuses to run as root, so as root the server runs as the user `postgres`
# (Debian's postgresql package makes it); otherwise as the calling user. Its data, socket
# and log live under $PG_DIR (default /tmp/qdlib-postgres), it listens on 127.0.0.1:$PG_PORT
# (default 55432) only, and trusts local connections (a test server: no password). Needs
# Debian's postgresql (initdb, pg_ctl; apt-get installs it as root where it is missing).
# Seen working on Debian 12 with PostgreSQL 15.
set -euo pipefail

PG_DIR=${PG_DIR:-/tmp/qdlib-postgres}
PG_PORT=${PG_PORT:-55432}
DATA=$PG_DIR/data

die() { echo "postgres_server: $*" >&2; exit 1; }

bin_dir() { # the folder holding initdb and pg_ctl, newest version first
    local d
    for d in $(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -rV); do
        [[ -x $d/initdb && -x $d/pg_ctl ]] && { echo "$d"; return 0; }
    done
    command -v initdb >/dev/null && command -v pg_ctl >/dev/null &&
        { dirname "$(command -v initdb)"; return 0; }
    return 1
}

install_packages() {
    bin_dir >/dev/null && return 0
    [[ $(id -u) == 0 ]] || die "not root: cannot apt-get install postgresql"
    command -v apt-get >/dev/null || die "no apt-get: cannot install postgresql"
    echo "postgres_server: apt-get install postgresql"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q --no-install-recommends postgresql >/dev/null ||
        { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends \
            postgresql >/dev/null; } || die "apt-get install postgresql failed"
    bin_dir >/dev/null || die "postgresql installed, but no initdb/pg_ctl found"
}

as_owner() { # run a command as the server's user
    if [[ $(id -u) == 0 ]]; then
        id postgres >/dev/null 2>&1 || die "no user postgres to run the server as"
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

running() { [[ -f $DATA/postmaster.pid ]] && as_owner "$(bin_dir)/pg_ctl" -D "$DATA" status >/dev/null 2>&1; }

start() {
    install_packages
    local bin
    bin=$(bin_dir)
    if running; then echo "postgres_server: already running on 127.0.0.1:$PG_PORT"; return 0; fi
    rm -rf "$PG_DIR"
    mkdir -p "$PG_DIR/socket"
    [[ $(id -u) == 0 ]] && chown -R postgres: "$PG_DIR"
    as_owner "$bin/initdb" -D "$DATA" -U postgres --auth=trust -E UTF8 >"$PG_DIR/initdb.log" 2>&1 ||
        die "initdb failed: $(tail -3 "$PG_DIR/initdb.log")"
    as_owner "$bin/pg_ctl" -D "$DATA" -l "$PG_DIR/server.log" -w -t 60 \
        -o "-h 127.0.0.1 -p $PG_PORT -k $PG_DIR/socket" start >/dev/null ||
        die "the server did not start: $(tail -3 "$PG_DIR/server.log")"
    echo "postgres_server: running on 127.0.0.1:$PG_PORT ($(as_owner "$bin/pg_ctl" --version))"
}

stop() {
    if running; then as_owner "$(bin_dir)/pg_ctl" -D "$DATA" -m fast -w stop >/dev/null; fi
    rm -rf "$PG_DIR"
    echo "postgres_server: stopped"
}

case ${1:-} in
start) start ;;
stop) stop ;;
url) echo "postgresql+psycopg://postgres@127.0.0.1:$PG_PORT/postgres" ;;
*) die "usage: $0 start|url|stop" ;;
esac
