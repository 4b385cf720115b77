//! Learning that stays on through bad data, end to end: `xcav evaluate` injects each fault into
//! a learning run of the golden sample (the machine whose golden model is already good, so a
//! learner that learns the fault shows), then scores the weights the learner published on a
//! clean run. Faults: soil resisting arm and bucket into the stall band, a boom stalled at
//! relief, a faster task that saturates the pump, and a lasting payload change.
//!
//! What protects the weights here is the learner's gating, not its rollback guard: in every
//! faulted learning run the guard publishes every candidate (its `rollback guard … kept=0
//! fallbacks=0` lines, measured 2026-12-17), and with `[learner] rollback_guard = false` the
//! published weights end within +0.26 percentage points of the cleanly adapted ones, inside
//! the bounds below. So this test passes without the guard, and cannot be made to fail
//! without it at this length: the guard refuses a candidate only when it predicts its
//! held-out ring worse than the golden weights (4–5 % here against the adapted 1 %) or more
//! than 10 % worse than the last published weights, and a drift published every 10 ticks
//! never moves 10 % between two publishes; during a fault the ring holds the faulted samples
//! too, and the run ends about 3 s after the last fault. Even soil deep in the stall band
//! (250–280 kN on the arm) was published unchanged (arm +0.56 points unguarded, +0.61
//! guarded). The guard's own test, which fails without it, is
//! `services/learner/tests/guard.rs` (20 s of digging, then 40 s of normal work).

use crate::common;

use std::time::Duration;

use crate::common::{run_xcav, text, TempDir};

#[test]
fn after_each_fault_the_published_weights_predict_no_worse_than_golden() {
    let dir = TempDir::new("bad-data");
    let stack = common::leveling_stack(&dir, "lockstep", 30.0);
    let short = std::fs::read_to_string(&stack)
        .unwrap()
        .replace("strokes = 6", "strokes = 2");
    std::fs::write(&stack, short).unwrap();
    // The two strokes run from about 11.5 to 32 s (after the calibration excursion).
    let cfg = format!(
        r#"stack = "stack.toml"
seeds = [7]
feedback_gain = 1000.0

[[machine]]
name = "golden"
about = "the golden sample"
file = "{root}/configs/machines/xcav11.toml"
simulator = "{root}/configs/machines/xcav11.sim.toml"
tolerance_seed = 1
mode = "normal"

[[bad_data]]
name = "digging"
about = "soil against arm and bucket"
score_seed_offset = 100
# The fault windows sit on the strokes: the first starts at 11.5 s, after the calibration
# excursion and the approach.
load = [
  {{ start_s = 14.7, duration_s = 5.0, resist_kn = [0.0, 140.0, 90.0] }},
  {{ start_s = 23.7, duration_s = 5.0, resist_kn = [0.0, 140.0, 90.0] }},
]

[[bad_data]]
name = "stall"
about = "a boom load beyond relief"
score_seed_offset = 100
load = [{{ start_s = 16.7, duration_s = 3.0, resist_kn = [600.0, 0.0, 0.0] }}]

[[bad_data]]
name = "saturation"
about = "a faster task"
score_seed_offset = 100
task = {{ kind = "leveling", z = -1.6, x_start = 6.7, x_end = 4.0, speed = 0.45, accel = 0.7, bucket_angle = -0.8, strokes = 2, pause = 1.0 }}

[[bad_data]]
name = "payload"
about = "400 kg from 15 s on"
score_seed_offset = 100
load = [{{ start_s = 19.7, resist_kn = [0.0, 0.0, 0.0], payload_kg = 400.0 }}]
"#,
        root = common::root().display()
    );
    let cfg_path = dir.path("evaluate.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let out_dir = dir.path("out");
    let out = run_xcav(
        &[
            "evaluate",
            cfg_path.to_str().unwrap(),
            "--out-dir",
            out_dir.to_str().unwrap(),
            "--no-figures",
        ],
        Duration::from_secs(600),
    );
    assert!(
        out.status.success(),
        "xcav evaluate failed:\n{}",
        text(&out)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("report.json")).unwrap()).unwrap();
    let bad = report["evaluations"][0]["bad_data"]
        .as_array()
        .expect("bad_data results");
    assert_eq!(bad.len(), 4);
    for (b, fault) in bad
        .iter()
        .zip(report["setup"]["bad_data"].as_array().unwrap())
    {
        // report.json (launcher/src/evaluate/numbers.rs): the fits on the clean run, smoothed.
        let rmse = |weights: &str| -> Vec<f64> {
            (0..3)
                .map(|c| {
                    b["accuracy"]["smoothed"][weights][c]["rmse"]
                        .as_f64()
                        .unwrap_or_else(|| panic!("no finite {weights} RMSE"))
                })
                .collect()
        };
        let golden = rmse("golden");
        let clean = rmse("clean");
        let published = rmse("published");
        // Measured (2026-12-17): published ≤ 0.49 × golden (the payload's arm) and at most
        // +0.22 percentage points against the weights adapted on clean data (the saturated
        // bucket); without the rollback guard ≤ 0.48 × golden and +0.26 (the saturated arm).
        for c in 0..3 {
            assert!(
                published[c] <= 0.7 * golden[c],
                "{} cylinder {c}: published {:.2} % vs golden {:.2} %",
                fault["name"],
                published[c],
                golden[c]
            );
            assert!(
                published[c] <= clean[c] + 0.6,
                "{} cylinder {c}: published {:.2} % vs adapted on clean data {:.2} %",
                fault["name"],
                published[c],
                clean[c]
            );
        }
    }
}
