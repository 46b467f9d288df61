#!/usr/bin/env bash
# Installs co2ta with its test extras, starts the local services the tests use, runs the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-env.sh
./scripts/start-services.sh
export CO2TA_TEST_POSTGRES_URL=${CO2TA_TEST_POSTGRES_URL:-postgresql+psycopg://postgres@127.0.0.1:5432/test}
exec .venv/bin/python -m pytest -q "$@"
