#!/usr/bin/env bash
# The benchmarks and throughput of docs/performance.md, measured and written to
# docs/reports/performance.json (the table under `<!-- table report:
# docs/reports/performance.json throughput -->`; `UPDATE_DOCS=1 cargo test --release --test
# readme` writes it into docs/performance.md, and tests/readme.rs checks it): the criterion
# benchmarks of lomonet, the plant model and the controller's tick (their medians), then the
# golden-sample collection, the training of the three models and a lockstep run, timed.
# About 10 minutes on 2 cores, from anywhere; needs python3 (to read criterion's JSON).
set -euo pipefail
cd "$(dirname "$0")/../.."
out=docs/reports/performance.json
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export CARGO_TERM_COLOR=never

cargo build --release --quiet
xcav=target/release/xcav
rm -rf target/criterion
cargo bench --quiet -p lomonet --bench lmn >"$work/lomonet.log" 2>&1
cargo bench --quiet -p excavator --bench plant >"$work/excavator.log" 2>&1
cargo bench --quiet -p xcav-controller --bench tick >"$work/tick.log" 2>&1

# seconds COMMAND…: wall time of one command, its output to the work folder.
seconds() {
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >"$work/cmd.log" 2>&1 || { cat "$work/cmd.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  awk "BEGIN { printf \"%.1f\", $t1 - $t0 }"
}
collect_s=$(seconds "$xcav" -q collect --domain perf-collect --record "$work/golden.mcap")
"$xcav" -q init "$work/defaults" >/dev/null 2>&1
# The collection's length: `[run] duration_s` of the embedded collection stack, resolved.
collect_len=$("$xcav" -q check "$work/defaults/configs/collect.toml" |
  sed -nE '1,/^\[plant\]/s/^duration_s = ([0-9.]+).*/\1/p')
train_s=$(seconds "$xcav" -q train "$work/golden.mcap" --out-dir "$work/models")
# Lockstep throughput without the start-up: a 60 s and a 10 s run of the default plan.
lockstep60_s=$(seconds "$xcav" -q run --domain perf-lockstep --clock lockstep --duration 60 \
  --record "$work/lockstep60.mcap")
lockstep10_s=$(seconds "$xcav" -q run --domain perf-lockstep --clock lockstep --duration 10 \
  --record "$work/lockstep10.mcap")

python3 - "$out.tmp" "$collect_s" "${collect_len:-?}" "$train_s" "$lockstep60_s" "$lockstep10_s" <<'EOF'
import datetime, glob, json, os, sys

out, collect_s, collect_len, train_s, lockstep60_s, lockstep10_s = sys.argv[1:]
medians = {}
for f in glob.glob("target/criterion/**/new/estimates.json", recursive=True):
    bench = json.load(open(os.path.join(os.path.dirname(f), "benchmark.json")))
    medians[bench["full_id"]] = json.load(open(f))["median"]["point_estimate"]

def ns(name):
    if name not in medians:
        sys.exit(f"no criterion result for {name!r}: {sorted(medians)}")
    return medians[name]

def time(ns_):
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns_ >= scale:
            return f"{ns_ / scale:.2f} {unit}"
    return f"{ns_:.0f} ns"

plant = "plant {}: 1 simulated second (1000 x 1 ms, 100 ticks)"
rows = [
    ["LoLiMoT training, 110 LLMs, 60 000 × 3", time(ns("train/train_110_llms_60000x3")), "≤ 2 s", "`cargo bench -p lomonet`"],
    ["LMN `predict`, 110 LLMs", time(ns("predict_110_llms")), "≤ 1 µs", "`cargo bench -p lomonet`"],
    ["local RLS update, 110 LLMs", time(ns("rls_update_110_llms")), "≤ 2 µs", "`cargo bench -p lomonet`"],
]
for m in ("xcav11", "xcav14"):
    rows.append([f"plant model alone ({m})", f"{1e9 / ns(plant.format(m)):.0f}× realtime", "≥ 1000×", "`cargo bench -p excavator`"])
what = {
    "controller_tick": "controller tick ({}): the step and the envelope, per state",
    "controller_step": "controller step ({}): inverse model and position loop",
    "envelope_apply": "safety envelope ({})",
}
for group, label in what.items():
    for c in ("boom", "arm", "bucket"):
        rows.append([label.format(c), time(ns(f"{group}/{c}")), "", "`cargo bench -p xcav-controller --bench tick`"])
rows += [
    [f"golden-sample collection, {collect_len} s at 100 Hz, lockstep", f"{collect_s} s wall", "", "`xcav collect`"],
    ["training the three Table 1 models from it", f"{train_s} s", "", "`xcav train`"],
    ["lockstep stack (7 processes), the default plan", f"{5000 / (float(lockstep60_s) - float(lockstep10_s)):.0f} ticks/s (60 s of plan in {lockstep60_s} s wall, start-up included)", "", "`xcav run --clock lockstep`"],
]
report = {
    "measured": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"),
    "how": f"docs/reports/performance.sh ({os.cpu_count()} CPUs)",
    "tables": {"throughput": {"columns": ["what", "measured", "target", "how"], "rows": rows}},
}
with open(out, "w") as f:
    json.dump(report, f, indent=2, ensure_ascii=False)
    f.write("\n")
EOF
mv "$out.tmp" "$out"
echo "wrote $out" >&2
