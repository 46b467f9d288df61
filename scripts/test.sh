#!/usr/bin/env bash
# Installs co2ta with its test extras, starts the local services the tests use, runs the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-env.sh
./scripts/start-services.sh
# The portal's browser tests drive the system Chromium (Debian package; Playwright never downloads one).
if [ ! -x /usr/bin/chromium ]; then
    if ! command -v apt-get >/dev/null; then
        echo "the browser tests need /usr/bin/chromium; install Chromium (Debian: apt-get install chromium)" >&2
        exit 1
    fi
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium fonts-dejavu-core >/dev/null
fi
export CO2TA_TEST_POSTGRES_URL=${CO2TA_TEST_POSTGRES_URL:-postgresql+psycopg://postgres@127.0.0.1:5432/test}
# Two test processes (xdist), each test file whole in one of them: the CPU-light tests (HTTP, database
# waits) fill the cores beside the heavy ones, and a heavy test's SQLite and PostgreSQL runs (1000
# submissions, worker kills) never compete with each other.
# The test that restarts the shared PostgreSQL server runs alone, after the others: beside them it
# would cut their connections. Exit status 5 is pytest's "no test selected" (arguments naming only
# tests of the other run).
run_pytest() {
    local status=0
    .venv/bin/python -m pytest -q "$@" || status=$?
    [ "$status" -eq 0 ] || [ "$status" -eq 5 ] || exit "$status"
}
run_pytest -n "${CO2TA_TEST_PROCESSES:-2}" --dist loadfile -m "not disruptive" "$@"
run_pytest -m disruptive "$@"
