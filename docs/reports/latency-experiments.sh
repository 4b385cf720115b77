#!/usr/bin/env bash
# Reruns the stack variants docs/latency.md compares and writes each run's `xcav latency --json`
# report beside its comparison file: docs/reports/<experiment>/<variant>.json (the tables are
# `xcav latency --compare docs/reports/<experiment>/compare.toml`; tests/readme.rs checks them).
#
# Realtime runs, 30 s each, about 12 minutes in all: run it as root (SCHED_FIFO, mlockall) on an
# otherwise idle machine, from the repository's root, after `cargo build --release`. Variants
# are the embedded default stack (`xcav init`) edited by sed, so they follow the default.
set -euo pipefail
cd "$(dirname "$0")/../.."
xcav=target/release/xcav
work=$(mktemp -d)
burners=()
cleanup() {
  for p in "${burners[@]}"; do kill "$p" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
"$xcav" -q init "$work/defaults" >/dev/null
base="$work/defaults/configs/leveling.toml"

# variant NAME SED-SCRIPT: the default stack edited by sed, beside it (its relative paths hold).
variant() {
  sed -e "$2" "$base" >"$work/defaults/configs/$1.toml"
  echo "$work/defaults/configs/$1.toml"
}

# run EXPERIMENT VARIANT STACK [xcav run options…]: 30 s, then the report, written atomically.
run() {
  local out="docs/reports/$1/$2.json" stack="$3"
  shift 3
  mkdir -p "$(dirname "$out")"
  echo "== $out" >&2
  "$xcav" -q run "$stack" --duration 30 --record "$work/run.mcap" --replace "$@"
  "$xcav" latency "$work/run.mcap" --json >"$out.part"
  mv "$out.part" "$out"
}

# burn N: N busy loops (`yes`) until `unburn`.
burn() { for _ in $(seq "$1"); do yes >/dev/null & burners+=($!); done; }
unburn() {
  for p in "${burners[@]}"; do kill "$p" 2>/dev/null || true; done
  burners=()
}

# How the three controllers share CPU 0.
run share-cpu0 default "$base"
run share-cpu0 no-yield "$(variant no-yield 's/yield_to_peers = true/yield_to_peers = false/')"
run share-cpu0 priorities "$(variant priorities '
  s/yield_to_peers = true/yield_to_peers = false/
  /name = "ctrl-boom"/,/^realtime/ s/priority = 80/priority = 82/
  /name = "ctrl-arm"/,/^realtime/ s/priority = 80/priority = 81/')"
run share-cpu0 one-spinner "$(variant one-spinner '
  /name = "ctrl-arm"/,/^realtime/ s/^wait = .*/wait = { strategy = "block" }/
  /name = "ctrl-bucket"/,/^realtime/ s/^wait = .*/wait = { strategy = "block" }/')"
run share-cpu0 spread "$(variant spread '
  /name = "ctrl-bucket"/,/^realtime/ s/cpus = \[0\]/cpus = [1]/
  /name = "plant"/,/^realtime/ s/^wait = .*/wait = { strategy = "block" }/')"

# A plant that is not a metronome: 2 ms sampling jitter on a clock 1 % fast or slow.
run plant-clock punctual "$base"
run plant-clock fast "$(variant fast '/^mode = "power"/a clock_rate = 0.99\nsampling_jitter_us = 2000.0')"
run plant-clock slow "$(variant slow '/^mode = "power"/a clock_rate = 1.01\nsampling_jitter_us = 2000.0')"

# Wait strategies for every process, with and without the realtime settings, and beside two
# CPU burners.
run wait-strategies default "$base"
run wait-strategies default-no-realtime "$base" --no-realtime
run wait-strategies block "$base" --wait block
run wait-strategies block-no-realtime "$base" --wait block --no-realtime
run wait-strategies spin-yield-no-realtime "$base" --wait spin-yield --no-realtime
burn 2
run wait-strategies default-burners "$base"
run wait-strategies block-no-realtime-burners "$base" --wait block --no-realtime
unburn
