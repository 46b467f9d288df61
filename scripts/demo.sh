#!/usr/bin/env bash
# Installs co2ta and runs the main job on the embedded default: SQLite, the local worker pool,
# and the official CO2MPAS demo input shipped in the package.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup-env.sh
exec .venv/bin/co2ta demo "$@"
