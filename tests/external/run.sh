#!/usr/bin/env bash
# The outputs as other tools read them: every Parquet file of a sample run and of the CEINMS-RT
# excerpt, opened by pyarrow and DuckDB and held to schemas/ (check_parquet.py); their MCAP
# exports opened by the official Python mcap reader (check_mcap.py); the HTML reports laid out
# and measured by headless Chromium (check_report.py). The readers are installed here from
# PyPI, pinned; Chromium from apt when the machine lacks it and this runs as root. CI runs
# this after `cargo test`.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY="${PYTHON:-python3}"
DEPS="${EMGPIPE_PYDEPS:-$HOME/.cache/emgpipe-pydeps}"
export PYTHONPATH="$DEPS${PYTHONPATH:+:$PYTHONPATH}"
if ! "$PY" -c "import pyarrow, duckdb, mcap" 2>/dev/null; then
  mkdir -p "$DEPS"
  # A machine that cannot reach PyPI skips the check, loudly; a check that runs and fails
  # fails the job.
  if ! "$PY" -m pip install --quiet --disable-pip-version-check --target "$DEPS" \
    "pyarrow==26.0.1" "duckdb==2.0.1" "mcap==1.6.0"; then
    echo "SKIPPED: pyarrow, DuckDB and mcap could not be installed from PyPI; the external-reader check did not run"
    exit 0
  fi
fi
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
# The debug binary `cargo test` built (its numeric crates are optimized in that profile too).
cargo run --locked --quiet -- run --dataset datasets/sample --out "$out/sample" >/dev/null
# The 4 s excerpt's model does not beat its linear baseline (the run says so and would exit 2):
# its files are what this script checks.
cargo run --locked --quiet -- run --dataset tests/fixtures/ceinmsrt-excerpt.toml --out "$out/excerpt" --accept-poor-fits >/dev/null
"$PY" tests/external/check_parquet.py "$out/sample" "$out/excerpt" datasets/sample/ground_truth
cargo run --locked --quiet -- export --dataset datasets/sample --out "$out/sample"
cargo run --locked --quiet -- export --dataset tests/fixtures/ceinmsrt-excerpt.toml --out "$out/excerpt"
"$PY" tests/external/check_mcap.py "$out/sample" "$out/excerpt"
if ! command -v chromium >/dev/null 2>&1 && [[ "$(id -u)" == 0 ]]; then
  started=$(date +%s)
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null || true
  echo "installed chromium in $(( $(date +%s) - started )) s"
fi
if command -v chromium >/dev/null 2>&1 || [[ -n "${CHROMIUM:-}" ]]; then
  "$PY" tests/external/check_report.py "$out/sample/report" "$out/excerpt/report"
else
  echo "SKIPPED: no chromium (apt-get install chromium); the reports were not checked in a browser"
fi
