# Shared by scripts/reproduce.sh and scripts/test.sh: make ./.venv with exo_pin installed.
# Idempotent: a second run only re-checks the install (a few seconds).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${EXO_PIN_VENV:-$ROOT/.venv}"
EXTRAS="${1:-}"
if [ ! -x "$VENV/bin/python" ]; then
  echo "[exo_pin] creating virtual environment $VENV"
  python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip 2>&1 | grep -v '^WARNING: Location' || true
fi
stamp="$VENV/.exo_pin-installed$EXTRAS"
if [ ! -f "$stamp" ] || [ "$ROOT/pyproject.toml" -nt "$stamp" ]; then
  echo "[exo_pin] installing exo_pin$EXTRAS into $VENV"
  "$VENV/bin/python" -m pip install --quiet -e "$ROOT$EXTRAS" 2>&1 | grep -v '^WARNING: Location' || true
  "$VENV/bin/python" -c "import exo_pin" && touch "$stamp"
fi
PY="$VENV/bin/python"
