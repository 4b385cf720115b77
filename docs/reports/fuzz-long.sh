#!/usr/bin/env bash
# The long fuzzing run of docs/fuzzing.md: every fuzz property at XCAV_FUZZ_CASES cases (20 000
# by default), one crate at a time, one property at a time, at low priority and under a memory
# limit, then docs/reports/fuzz-long.json (the table under `<!-- table report:
# docs/reports/fuzz-long.json runs -->`; `UPDATE_DOCS=1 cargo test --release --test readme`
# writes it into docs/fuzzing.md, and tests/readme.rs checks it). Wall time includes what
# cargo builds first. Run from anywhere, after `cargo test --workspace --release --no-run`.
set -euo pipefail
cd "$(dirname "$0")/../.."
cases="${XCAV_FUZZ_CASES:-20000}"
out=docs/reports/fuzz-long.json
rows=()

# suite LABEL CARGO-TEST-ARGS…: runs one crate's properties and adds its row.
suite() {
  local label="$1" log
  shift
  log=$(mktemp)
  local t0 t1
  t0=$(date +%s.%N)
  # Failures are what this run is for: a failing suite is a row, not the end of the script.
  (ulimit -v 8000000; XCAV_FUZZ_CASES="$cases" nice -n 19 cargo test --release "$@" --test-threads 1) \
    >"$log" 2>&1 || true
  t1=$(date +%s.%N)
  # libtest's summary: "test result: ok. 6 passed; 0 failed; … finished in 56.90s".
  local result passed failed secs
  result=$(grep -E '^test result:' "$log" | tail -1)
  if [ -z "$result" ]; then
    echo "$label: no test result (see $log)" >&2
    exit 1
  fi
  passed=$(sed -E 's/.* ([0-9]+) passed.*/\1/' <<<"$result")
  failed=$(sed -E 's/.* ([0-9]+) failed.*/\1/' <<<"$result")
  secs=$(sed -E 's/.*finished in ([0-9.]+)s.*/\1/' <<<"$result")
  local n=$((passed + failed)) failures="none"
  [ "$failed" -gt 0 ] && failures="$failed: $(grep -E '^    [a-z_:]+$' "$log" | tr -d ' ' | paste -sd, -)"
  rows+=("$(printf '["%s", "%s × %s", "%.1f s", "%.1f s", "%s"]' \
    "$label" "$n" "$cases" "$secs" "$(awk "BEGIN { print $t1 - $t0 }")" "$failures")")
  echo "$label: $n properties, $failures, ${secs} s" >&2
  rm -f "$log"
}

suite lomonet -p lomonet --test lomonet -- fuzz::
suite excavator -p excavator --test excavator -- fuzz::
suite xcav-stack -p xcav-stack --test fuzz --
suite "xcav (tests/fuzz.rs)" -p xcav --test fuzz --
suite "xcav (decoded recordings)" -p xcav --bin xcav -- decoded_fuzz

body=$(printf '%s,\n      ' "${rows[@]}")
tmp="$out.tmp"
cat >"$tmp" <<EOF
{
  "measured": "$(date -u +%Y-%m-%d)",
  "how": "docs/reports/fuzz-long.sh (XCAV_FUZZ_CASES=$cases, $(nproc) CPUs)",
  "tables": {
    "runs": {
      "columns": ["crate", "tests × cases", "test time", "wall time (cargo included)", "failures"],
      "rows": [
      ${body%,*}
      ]
    }
  }
}
EOF
mv "$tmp" "$out"
echo "wrote $out" >&2
