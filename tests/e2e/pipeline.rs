//! The model pipeline: `xcav collect` (golden sample, normal mode) → `xcav train` → model files
//! the controllers accept.

use std::time::Duration;

use crate::common::*;

#[test]
fn collect_then_train_produces_models_for_all_three_cylinders() {
    let dir = TempDir::new("pipeline");
    let rec = dir.path("collect.mcap");
    let d = domain("pipeline");
    let out = run_xcav(
        &[
            "collect",
            "--domain",
            &d,
            "--out",
            rec.to_str().expect("utf8"),
            "--quiet",
        ],
        Duration::from_secs(240),
    );
    assert!(out.status.success(), "collect failed:\n{}", text(&out));
    assert_no_processes_left(&d);
    let models = dir.path("models");
    let out = run_xcav(
        &[
            "train",
            rec.to_str().expect("utf8"),
            "--out-dir",
            models.to_str().expect("utf8"),
            "--size-factor",
            "0.2",
        ],
        Duration::from_secs(240),
    );
    let log = text(&out);
    assert!(out.status.success(), "train failed:\n{log}");
    for (name, table1) in [("boom", 110), ("arm", 90), ("bucket", 51)] {
        let m = lomonet::Lmn::load(&models.join(format!("{name}.json"))).expect("model loads");
        assert_eq!(m.metadata().get("cylinder").map(String::as_str), Some(name));
        assert!(
            m.n_models() >= 2 && m.n_models() <= (table1 as f64 * 0.2).round() as usize,
            "{name}: {} LLMs",
            m.n_models()
        );
        let delay: usize = m
            .metadata()
            .get("delay_ticks")
            .and_then(|d| d.parse().ok())
            .expect("delay stored");
        assert!(
            (5..=30).contains(&delay),
            "{name}: plausible dead time {delay} ticks"
        );
        assert!(
            log.contains(&format!("{name}: ")),
            "progress/summary line for {name}"
        );
    }
}
