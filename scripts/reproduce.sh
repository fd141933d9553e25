#!/usr/bin/env bash
# Set up exo_pin on a fresh machine, then run its main job.
# Usage: bash scripts/reproduce.sh [exo-pin arguments]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh" ""
cd "$ROOT"
if [ "$#" -eq 0 ]; then set -- reproduce; fi
"$VENV/bin/exo-pin" "$@"
