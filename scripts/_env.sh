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
  # Compile the closed loop's kernels now (numba caches them), so that the first run is warm.
  echo "[exo_pin] compiling the kernels (about 30 s, once per install)"
  warm="$(mktemp -d)"
  "$VENV/bin/exo-pin" run set2_lsp --controller FARC+C2 --set duration_s=0.01 --out "$warm/run" \
    --no-progress > /dev/null 2>&1 || echo "[exo_pin] (the kernels compile on the first run instead)"
  rm -rf "$warm"
fi
PY="$VENV/bin/python"
