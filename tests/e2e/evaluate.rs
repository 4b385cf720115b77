//! `xcav evaluate` end to end, shortened: the similar machine (power mode), one seed, a short
//! leveling task and one held-out sloping run. The adapted model must beat the golden-sample
//! model on every cylinder, in-sample and held out, and every figure must be written.

use std::path::PathBuf;
use std::process::Command;

fn xcav() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_xcav"))
}

#[test]
fn a_short_evaluation_adapts_every_cylinder_beyond_the_golden_sample() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("xcav-evaluate-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A two-stroke version of the default stack, and an evaluation of the similar machine.
    let stack = std::fs::read_to_string(root.join("configs/leveling.toml"))
        .unwrap()
        .replace("strokes = 6", "strokes = 2")
        .replace(
            "\"machines/",
            &format!("\"{}/configs/machines/", root.display()),
        )
        .replace("\"../models/", &format!("\"{}/models/", root.display()))
        .replace("checkpoint_dir = \"../runs/weights\"", "");
    std::fs::write(dir.join("stack.toml"), stack).unwrap();
    let cfg = format!(
        r#"stack = "stack.toml"
seeds = [7]
feedback_gain = 1000.0

[[machine]]
name = "similar"
about = "power mode"
file = "{root}/configs/machines/xcav11.toml"
simulator = "{root}/configs/machines/xcav11.sim.toml"
tolerance_seed = 7
mode = "power"

[[held_out]]
name = "sloping"
about = "a short slope"
task = {{ kind = "sloping", z_start = -1.8, x_start = 6.7, x_end = 4.0, slope_percent = 15.0, speed = 0.3, accel = 0.5, bucket_angle = -0.8, strokes = 2, pause = 1.0 }}
"#,
        root = root.display()
    );
    std::fs::write(dir.join("evaluate.toml"), cfg).unwrap();
    let out = Command::new(xcav())
        .arg("evaluate")
        .arg(dir.join("evaluate.toml"))
        .arg("--out-dir")
        .arg(dir.join("out"))
        .output()
        .expect("xcav evaluate runs");
    assert!(
        out.status.success(),
        "xcav evaluate failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/report.json")).unwrap()).unwrap();
    let e = &report["evaluations"][0];
    // `xcav evaluate`'s report.json (launcher/src/evaluate/numbers.rs): per scoring, the fits
    // of each set of weights, per cylinder.
    let rmse = |fits: &serde_json::Value| -> Vec<f64> {
        (0..3)
            .map(|c| fits[c]["rmse"].as_f64().expect("finite RMSE"))
            .collect()
    };
    for scoring in ["smoothed", "truth"] {
        let fits = &e["accuracy"][scoring];
        let golden = rmse(&fits["golden_fixed"]);
        let adapted = rmse(&fits["adapted_in_sample"]);
        assert_eq!(report["setup"]["held_out"][0]["name"], "sloping");
        let golden_held = rmse(&fits["held_out"][0]["golden"]);
        let adapted_held = rmse(&fits["held_out"][0]["adapted"]);
        for c in 0..3 {
            // Measured (power mode, 2 strokes): golden 9.5–25 %, adapted 0.8–3.0 % (ratio ≤ 0.31).
            assert!(
                adapted[c] < 0.5 * golden[c],
                "{scoring} cylinder {c}: adapted {} vs golden {} in-sample",
                adapted[c],
                golden[c]
            );
            assert!(
                adapted_held[c] < 0.5 * golden_held[c],
                "{scoring} cylinder {c}: adapted {} vs golden {} held out",
                adapted_held[c],
                golden_held[c]
            );
        }
    }
    // Learning at least halves the feed-forward speed-tracking error of every cylinder
    // (measured: 46 / 75 / 77 % fixed, 13 / 12 / 24 % learning).
    for c in 0..3 {
        let fixed = e["fixed"]["speed"][c]["rmse_percent"].as_f64().unwrap();
        let learning = e["learning"]["speed"][c]["rmse_percent"].as_f64().unwrap();
        assert!(
            learning < 0.5 * fixed,
            "cylinder {c}: learning {learning} vs fixed {fixed}"
        );
    }
    for f in [
        "fig6-similar-fixed.png",
        "fig7-similar-learning.png",
        "fig8-height-error.png",
        "boom-inverse.png",
    ] {
        let bytes = std::fs::read(dir.join("out").join(f)).unwrap_or_else(|_| panic!("{f}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{f} is a PNG");
    }
    let md = std::fs::read_to_string(dir.join("out/report.md")).unwrap();
    assert!(md.contains("## Targets"), "{md}");
    if std::env::var_os("XCAV_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
