#!/usr/bin/env bash
# Set up (if needed) and run a simulated mission end to end: `bash scripts/run.sh [fsactors start options]`.
# Default: the FS skidpad in lockstep simulation; the report lands in runs/<timestamp>/report.json.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/fsactors ] || bash scripts/setup.sh
exec .venv/bin/fsactors start --mission skidpad "$@"
