//! The report of `xcav evaluate`: markdown tables, each saying what it measures.

use std::fmt::Write;

use anyhow::Result;
use shm_types::{cylinder_name, N_CYLINDERS};

use super::numbers::{MachineRow, Measured, Report, RunNumbers, Setup};
use super::score::Fit;
use super::{Accuracy, BadDataWeights};

/// Targets of the evaluation (see the README).
pub const TARGET_IN_SAMPLE: f64 = 1.5;
/// Held-out model RMSE target [%].
pub const TARGET_HELD_OUT: f64 = 2.5;
/// Max |height error| target with learning and feedback [cm].
pub const TARGET_HEIGHT_CM: f64 = 2.0;
/// Feed-forward speed-tracking target with learning [% of max |v_R|].
pub const TARGET_TRACKING: f64 = 4.0;
/// What a fault may cost the published weights against learning on clean data [percentage
/// points of RMSE].
pub const TARGET_BAD_DATA_COST: f64 = 1.0;
/// Convergence target [s from the first update].
pub const TARGET_CONVERGENCE_S: f64 = 20.0;

/// The paper's own accuracy figures, for comparison (its real machine, its metric).
pub const PAPER_ACCURACY: &str =
    "For comparison, the paper (on its real machine, Tables 2 and 3): golden-sample \
     models 4.0–4.8 % in normal mode and 4.6–6.5 % in power mode, adapted 1.4–3.2 %. Its \
     similar machine is closest to `similar-normal` here; `similar` (power mode) is harsher.";

/// A table's header and rule: three leading columns, one per cylinder, perhaps one more.
fn head(leading: &str, last: Option<&str>) -> String {
    let mut header = leading.to_string();
    let mut rule = String::from("| --- | --- | --- |");
    for c in 0..N_CYLINDERS {
        header.push_str(&format!(" {} |", cylinder_name(c)));
        rule.push_str(" --- |");
    }
    if let Some(last) = last {
        header.push_str(&format!(" {last} |"));
        rule.push_str(" --- |");
    }
    format!("{header}\n{rule}")
}

/// Mean and worst of a set of values (NaN-free input expected; NaN shows as such).
/// The evaluation smoother of each cylinder, as training writes it into the models: its half
/// window and its −3 dB bandwidth at `period_s`.
pub(super) fn smoother_caption(period_s: f64) -> Result<String> {
    let mut parts = Vec::new();
    for c in 0..N_CYLINDERS {
        let p = excavator::features::FeaturePipeline::for_training(c, 0, 0.0);
        let bw = p.smoother(period_s)?.bandwidth_hz();
        parts.push(format!(
            "{} ±{} ticks, −3 dB at {bw:.2} Hz",
            cylinder_name(c),
            p.half_window
        ));
    }
    Ok(parts.join("; "))
}

fn mean_max(x: &[f64]) -> (f64, f64) {
    let mean = x.iter().sum::<f64>() / x.len().max(1) as f64;
    let max = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, max)
}

fn fit_cell(fits: &[Fit]) -> String {
    let (m, w) = mean_max(&fits.iter().map(|f| f.rmse).collect::<Vec<_>>());
    let (r2, _) = mean_max(&fits.iter().map(|f| f.r2).collect::<Vec<_>>());
    if fits.len() > 1 {
        format!("{m:.2} % / {r2:.3} ({w:.2})")
    } else {
        format!("{m:.2} % / {r2:.3}")
    }
}

fn opt_cell(x: &[Option<f64>], unit: &str) -> String {
    if x.iter().any(Option::is_none) {
        return "never".into();
    }
    let v: Vec<f64> = x.iter().flatten().copied().collect();
    let (m, w) = mean_max(&v);
    if v.len() > 1 {
        format!("{m:.1}{unit} ({w:.1})")
    } else {
        format!("{m:.1}{unit}")
    }
}

/// Rows of the accuracy tables: (weights, data).
fn accuracy_rows(setup: &Setup) -> Vec<(String, String)> {
    let mut rows = vec![
        ("golden sample".to_string(), "fixed run".to_string()),
        (
            "adapted".to_string(),
            "learning run (in-sample)".to_string(),
        ),
    ];
    for h in &setup.held_out {
        rows.push(("golden sample".into(), format!("held out: {}", h.name)));
        rows.push(("adapted, frozen".into(), format!("held out: {}", h.name)));
    }
    rows
}

/// One machine's evaluations (one per seed).
fn of<'a>(evals: &'a [Measured], m: &MachineRow) -> Vec<&'a Measured> {
    evals.iter().filter(|e| e.machine == m.name).collect()
}

/// The whole report (`report.md`), rendered from the numbers alone.
pub fn report(r: &Report) -> Result<String> {
    let (setup, evals) = (&r.setup, r.evaluations.as_slice());
    let machines: Vec<&MachineRow> = setup.machines.iter().collect();
    let mut s = String::new();
    let seeds_text = setup
        .seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    writeln!(s, "# xcav evaluate\n")?;
    writeln!(
        s,
        "Evaluation file `{}`, base stack `{}`; noise seeds {seeds_text}. Every run is \
         lockstep, {:.0} Hz, over the whole plan. Where a cell has a number in brackets, the first is \
         the mean over the seeds and the bracket the worst seed.\n",
        setup.evaluation_file,
        setup.stack_file,
        1.0 / setup.period_s
    )?;
    s.push_str(&machines_table(setup, &machines)?);
    s.push_str(&accuracy_tables(setup, &machines, evals)?);
    s.push_str(&tracking_tables(setup, &machines, evals)?);
    s.push_str(&leveling_table(setup, &machines, evals)?);
    if !setup.bad_data.is_empty() {
        s.push_str(&bad_data(setup, &machines, evals)?);
    }
    s.push_str(&targets(setup, &machines, evals)?);
    Ok(s)
}

/// The machines and the held-out runs.
fn machines_table(setup: &Setup, machines: &[&MachineRow]) -> Result<String> {
    let mut s = String::new();
    writeln!(s, "## Machines\n")?;
    writeln!(s, "| machine | file | tolerance seed | mode | dead band boom / arm / bucket | payload | what |")?;
    writeln!(s, "| --- | --- | --- | --- | --- | --- | --- |")?;
    for m in machines {
        let db: Vec<String> = m
            .dead_band_percent
            .iter()
            .map(|d| format!("{d:.1}"))
            .collect();
        writeln!(
            s,
            "| {} | {} | {} | {} | {} % | {:.0} kg | {} |",
            m.name,
            m.file,
            m.tolerance_seed,
            m.mode,
            db.join(" / "),
            m.payload_kg,
            m.about
        )?;
    }
    writeln!(s)?;
    if !setup.held_out.is_empty() {
        writeln!(s, "Held-out runs (the adapted weights of the feed-forward learning run, frozen, feed-forward only):\n")?;
        for h in &setup.held_out {
            writeln!(s, "- **{}**: {}", h.name, h.about)?;
        }
        writeln!(s)?;
    }
    Ok(s)
}

/// Model accuracy on smoothed and on true features (paper Tables 2 and 3).
fn accuracy_tables(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> Result<String> {
    let mut s = String::new();
    let smoothers = &setup.smoothers;
    let smoothed = format!(
        "Each cylinder's inverse model predicts the recorded command u(k − d) from the speed, \
         acceleration and Δp_sys of tick k, estimated from the sensors with the model's own \
         centred smoother ({smoothers}; `excavator::features`); tracking phase, |v| ≥ 4 mm/s. \
         RMSE in % of full deflection / R²."
    );
    let smoothed_of: fn(&Measured) -> &Accuracy = |e| &e.accuracy.smoothed;
    let truth_of: fn(&Measured) -> &Accuracy = |e| &e.accuracy.truth;
    for (title, what, accuracy_of) in [
        (
            "Model accuracy, smoothed features (paper Tables 2 and 3)",
            smoothed.as_str(),
            smoothed_of,
        ),
        (
            "Model accuracy, true features (simulator only)",
            "The same, on the simulator's true speed, acceleration and Δp_sys (hidden from the \
             stack): what the models are worth without estimation noise.",
            truth_of,
        ),
    ] {
        writeln!(s, "## {title}\n\n{what}\n")?;
        writeln!(s, "{}", head("| machine | weights | data |", None))?;
        for m in machines {
            let es = of(evals, m);
            for (r, (weights, data)) in accuracy_rows(setup).iter().enumerate() {
                let mut line = format!("| {} | {weights} | {data} |", m.name);
                for c in 0..N_CYLINDERS {
                    let fits: Vec<Fit> = es.iter().map(|e| accuracy_of(e).rows()[r][c]).collect();
                    write!(line, " {} |", fit_cell(&fits))?;
                }
                writeln!(s, "{line}")?;
            }
        }
        writeln!(s)?;
        if title.contains("smoothed") {
            writeln!(s, "{PAPER_ACCURACY}\n")?;
        }
    }
    Ok(s)
}

/// Speed tracking, feed-forward only, with convergence; the first stroke alone.
fn tracking_tables(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "## Speed tracking, feed-forward only (the paper's validation setting)\n\n\
         RMSE(v_R − v) in % of max |v_R| / R² over the tracking phase, v the simulator's true \
         speed. Convergence: seconds from the first RLS update (during the approach) until the \
         start of the stroke from which on every one-way stroke's RMSE stays within {}× that of \
         the last stroke in the same direction (the strokes alternate, and a cylinder's error \
         differs by direction).\n",
        setup.convergence_factor
    )?;
    writeln!(
        s,
        "{}",
        head(
            "| machine | weights | run |",
            Some("convergence boom / arm / bucket")
        )
    )?;
    let tracking_row = |runs: &[&RunNumbers]| -> String {
        let mut line = String::new();
        for c in 0..N_CYLINDERS {
            let v: Vec<Option<f64>> = runs.iter().map(|r| r.speed_rmse(c)).collect();
            let r2: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.speed[c].map(|x| x.r2))
                .collect();
            let _ = write!(line, " {} / {:.3} |", opt_cell(&v, " %"), mean_max(&r2).0);
        }
        line
    };
    for m in machines {
        let es = of(evals, m);
        let fixed: Vec<&RunNumbers> = es.iter().map(|e| &e.fixed).collect();
        let learning: Vec<&RunNumbers> = es.iter().map(|e| &e.learning).collect();
        writeln!(
            s,
            "| {} | golden sample | leveling |{} – |",
            m.name,
            tracking_row(&fixed)
        )?;
        let conv: Vec<String> = (0..N_CYLINDERS)
            .map(|c| {
                opt_cell(
                    &learning
                        .iter()
                        .map(|r| r.convergence_s[c])
                        .collect::<Vec<_>>(),
                    " s",
                )
            })
            .collect();
        writeln!(
            s,
            "| {} | learning | leveling |{} {} |",
            m.name,
            tracking_row(&learning),
            conv.join(" / ")
        )?;
        for (i, h) in setup.held_out.iter().enumerate() {
            let runs: Vec<&RunNumbers> = es.iter().map(|e| &e.held_out[i]).collect();
            writeln!(
                s,
                "| {} | adapted, frozen | held out: {} |{} – |",
                m.name,
                h.name,
                tracking_row(&runs)
            )?;
        }
    }
    writeln!(s)?;
    writeln!(s, "{}\n", left_out_note(setup, machines, evals))?;
    writeln!(
        s,
        "The first stroke alone (feed-forward, learning; RMSE(v_R − v) in % of the stroke's max \
         |v_R|, mean (worst seed)): what learning has reached before it has seen a stroke.\n"
    )?;
    writeln!(s, "{}", head("| machine | weights | run |", None))?;
    for m in machines {
        let es = of(evals, m);
        let mut line = format!("| {} | learning | first stroke |", m.name);
        for c in 0..N_CYLINDERS {
            let v: Vec<f64> = es
                .iter()
                .map(|e| e.learning.first_stroke.tracking[c])
                .collect();
            let (mean, worst) = mean_max(&v);
            write!(line, " {mean:.1} % ({worst:.1}) |")?;
        }
        writeln!(s, "{line}")?;
    }
    writeln!(s)?;
    Ok(s)
}

/// Leveling with position feedback: the height error.
fn leveling_table(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "## Leveling with position feedback\n\n\
         Feedback: {}. Height error z_TCP − z_ref over the tracking phase of the whole \
         plan, first stroke included (true TCP height); the last column is the first stroke \
         alone.\n",
        setup.feedback
    )?;
    writeln!(
        s,
        "| machine | weights | height RMSE | max abs error | within ±2 cm | max abs error, first stroke |"
    )?;
    writeln!(s, "| --- | --- | --- | --- | --- | --- |")?;
    for m in machines {
        let es = of(evals, m);
        let fixed_fb: fn(&Measured) -> &RunNumbers = |e| &e.fixed_feedback;
        let learning_fb: fn(&Measured) -> &RunNumbers = |e| &e.learning_feedback;
        for (label, run_of) in [("golden sample", fixed_fb), ("learning", learning_fb)] {
            let runs: Vec<&RunNumbers> = es.iter().map(|e| run_of(e)).collect();
            let h: Vec<_> = runs.iter().filter_map(|r| r.height).collect();
            let (rmse, rmse_w) = mean_max(&h.iter().map(|h| h.rmse_cm).collect::<Vec<_>>());
            let (mx, mx_w) = mean_max(&h.iter().map(|h| h.max_abs_cm).collect::<Vec<_>>());
            let (w2, _) = mean_max(&h.iter().map(|h| 100.0 * h.within_2cm).collect::<Vec<_>>());
            let (f, f_w) = mean_max(
                &runs
                    .iter()
                    .map(|r| r.first_stroke.height_max_cm)
                    .collect::<Vec<_>>(),
            );
            writeln!(
                s,
                "| {} | {label} | {rmse:.2} cm ({rmse_w:.2}) | {mx:.2} cm ({mx_w:.2}) | {w2:.1} % | {f:.2} cm ({f_w:.2}) |",
                m.name
            )?;
        }
    }
    writeln!(s)?;
    Ok(s)
}

/// Learning through bad data: what the learner published after each fault, scored on a clean
/// run next to the golden and the cleanly adapted weights.
fn bad_data(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "## Learning through bad data\n\n\
         Each fault is injected into a feed-forward learning run of the base task; the weights \
         the learner published at its end (what the rollback guard let through) are then frozen \
         and run, with a fresh noise seed, on the clean base task (a lasting change, such as a \
         payload, stays). Model RMSE on that clean run, smoothed features, in % of full \
         deflection / R², for the golden weights, the weights adapted on clean data (the \
         learning run above) and the weights published after the fault. The last column is the \
         speed tracking of the fault's own learning run (feed-forward, % of max |v_R|).\n"
    )?;
    for b in &setup.bad_data {
        writeln!(s, "- **{}**: {}", b.name, b.about)?;
    }
    writeln!(s)?;
    writeln!(
        s,
        "{}",
        head(
            "| machine | fault | weights |",
            Some("tracking during the fault boom / arm / bucket")
        )
    )?;
    for m in machines {
        let es = of(evals, m);
        for (i, b) in setup.bad_data.iter().enumerate() {
            for w in BadDataWeights::ALL {
                let mut line = format!("| {} | {} | {} |", m.name, b.name, w.label());
                for c in 0..N_CYLINDERS {
                    let fits: Vec<Fit> = es
                        .iter()
                        .map(|e| e.bad_data[i].accuracy.smoothed.get(w)[c])
                        .collect();
                    write!(line, " {} |", fit_cell(&fits))?;
                }
                if w == BadDataWeights::Published {
                    let cells: Vec<String> = (0..N_CYLINDERS)
                        .map(|c| {
                            let v: Vec<Option<f64>> = es
                                .iter()
                                .map(|e| e.bad_data[i].learning.speed_rmse(c))
                                .collect();
                            opt_cell(&v, " %")
                        })
                        .collect();
                    write!(line, " {} |", cells.join(" / "))?;
                } else {
                    line.push_str(" |");
                }
                writeln!(s, "{line}")?;
            }
        }
    }
    writeln!(s)?;
    Ok(s)
}

/// The Targets table: each target's worst value over the tuning machines, and apart from them
/// over the machines never tuned on (`held_out = true`).
fn targets(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> Result<String> {
    let tuning: Vec<&MachineRow> = machines.iter().copied().filter(|m| !m.held_out).collect();
    let held_out: Vec<&MachineRow> = machines.iter().copied().filter(|m| m.held_out).collect();
    let (a, b) = (
        target_values(setup, &tuning, evals),
        target_values(setup, &held_out, evals),
    );
    let mut s = String::new();
    writeln!(
        s,
        "## Targets (smoothed features; worst machine, seed and cylinder)\n\n\
         Decided on the tuning machines ({}); confirmed on the machines never tuned on ({}; the \
         Machines table says how each was used).\n",
        names(&tuning),
        if held_out.is_empty() {
            "none".to_string()
        } else {
            names(&held_out)
        }
    )?;
    writeln!(
        s,
        "| target | tuning: worst | where | met | held out: worst | where | met |"
    )?;
    writeln!(s, "| --- | --- | --- | --- | --- | --- | --- |")?;
    for ((t, va), (_, vb)) in a.iter().zip(&b) {
        if t.optional && va.is_empty() && vb.is_empty() {
            continue;
        }
        writeln!(s, "| {} | {} | {} |", t.name, t.cell(va), t.cell(vb))?;
    }
    Ok(s)
}

/// Machine names, comma separated.
fn names(machines: &[&MachineRow]) -> String {
    machines
        .iter()
        .map(|m| m.name.as_str())
        .collect::<Vec<_>>()
        .join(", ")
}

/// One row of the Targets table.
struct Target {
    name: String,
    limit: f64,
    /// The value must stay below the limit (the "< 2 cm" target), else at or below.
    strict: bool,
    /// Left out of the table when no machine has a value (the bad-data rows).
    optional: bool,
}

impl Target {
    /// "worst | where | met" of `values`. A target is met only by measured values: none, or a
    /// NaN among them, is not met.
    fn cell(&self, values: &[(f64, String)]) -> String {
        if values.is_empty() {
            return "no measurement | | **no**".to_string();
        }
        if let Some((_, at)) = values.iter().find(|(v, _)| v.is_nan()) {
            return format!("NaN | {at} | **no**");
        }
        let worst = values
            .iter()
            .fold(&values[0], |a, b| if b.0 > a.0 { b } else { a });
        let met = if self.strict {
            worst.0 < self.limit
        } else {
            worst.0 <= self.limit
        };
        format!(
            "{:.2} | {} | {}",
            worst.0,
            worst.1,
            if met { "yes" } else { "**no**" }
        )
    }
}

/// Every target with its values (value, where) over `machines`.
fn target_values(
    setup: &Setup,
    machines: &[&MachineRow],
    evals: &[Measured],
) -> Vec<(Target, Vec<(f64, String)>)> {
    let mut in_sample = Vec::new();
    let mut held = Vec::new();
    let mut height = Vec::new();
    let mut track = Vec::new();
    let mut conv = Vec::new();
    let mut worse = Vec::new();
    let mut cost = Vec::new();
    let mut wrong_sign = Vec::new();
    let mut falling = Vec::new();
    for m in machines {
        for e in of(evals, m) {
            let at = |c: usize| format!("{} seed {} {}", e.machine, e.seed, cylinder_name(c));
            for c in 0..N_CYLINDERS {
                let accuracy = &e.accuracy.smoothed;
                in_sample.push((accuracy.adapted_in_sample[c].rmse, at(c)));
                for (h, fits) in setup.held_out.iter().zip(&accuracy.held_out) {
                    held.push((fits.adapted[c].rmse, format!("{} ({})", at(c), h.name)));
                }
                if let Some(v) = e.learning.speed_rmse(c) {
                    track.push((v, at(c)));
                }
                conv.push((e.learning.convergence_s[c].unwrap_or(f64::INFINITY), at(c)));
                wrong_sign.push((e.dead_band[c].wrong_sign as f64, at(c)));
                falling.push((e.dead_band[c].falling as f64, at(c)));
            }
            for (b, r) in setup.bad_data.iter().zip(&e.bad_data) {
                for c in 0..N_CYLINDERS {
                    let fits = &r.accuracy.smoothed;
                    let (golden, clean, published) = (
                        fits.golden[c].rmse,
                        fits.clean[c].rmse,
                        fits.published[c].rmse,
                    );
                    worse.push((published - golden, format!("{} ({})", at(c), b.name)));
                    cost.push((published - clean, format!("{} ({})", at(c), b.name)));
                }
            }
            if let Some(h) = e.learning_feedback.height {
                height.push((h.max_abs_cm, format!("{} seed {}", e.machine, e.seed)));
            }
        }
    }
    let t = |name: String, limit: f64, strict: bool, optional: bool| Target {
        name,
        limit,
        strict,
        optional,
    };
    vec![
        (
            t(format!("adapted model RMSE in-sample ≤ {TARGET_IN_SAMPLE} %"), TARGET_IN_SAMPLE, false, false),
            in_sample,
        ),
        (
            t(format!("adapted model RMSE held out ≤ {TARGET_HELD_OUT} %"), TARGET_HELD_OUT, false, false),
            held,
        ),
        (
            t(
                format!("learning + feedback: max \\|height error\\| < {TARGET_HEIGHT_CM} cm"),
                TARGET_HEIGHT_CM,
                true,
                false,
            ),
            height,
        ),
        (
            t(
                format!("feed-forward, learning: speed tracking ≤ {TARGET_TRACKING} %"),
                TARGET_TRACKING,
                false,
                false,
            ),
            track,
        ),
        (
            t(
                format!("converged within {TARGET_CONVERGENCE_S:.0} s of the first update"),
                TARGET_CONVERGENCE_S,
                false,
                false,
            ),
            conv,
        ),
        (
            t(
                "adapted inverse through the dead band: wrong-sign commands = 0".into(),
                0.0,
                false,
                false,
            ),
            wrong_sign,
        ),
        (
            t(
                "adapted inverse through the dead band: falling commands = 0".into(),
                0.0,
                false,
                false,
            ),
            falling,
        ),
        (
            t(
                "after bad data: published RMSE − golden RMSE ≤ 0 (percentage points)".into(),
                0.0,
                false,
                true,
            ),
            worse,
        ),
        (
            t(
                format!("after bad data: published RMSE − RMSE adapted on clean data ≤ {TARGET_BAD_DATA_COST} (percentage points)"),
                TARGET_BAD_DATA_COST,
                false,
                true,
            ),
            cost,
        ),
    ]
}

/// Which feed-forward runs speed tracking left ticks out of, and how many (worst seed): the
/// ticks a command the safety envelope zeroed shaped (`report::overridden_ticks`).
fn left_out_note(setup: &Setup, machines: &[&MachineRow], evals: &[Measured]) -> String {
    let mut parts = Vec::new();
    for m in machines {
        let es = of(evals, m);
        let mut runs: Vec<(String, Vec<&RunNumbers>)> = vec![
            (
                "golden sample".into(),
                es.iter().map(|e| &e.fixed).collect(),
            ),
            ("learning".into(), es.iter().map(|e| &e.learning).collect()),
        ];
        for (i, h) in setup.held_out.iter().enumerate() {
            runs.push((
                format!("held out: {}", h.name),
                es.iter().map(|e| &e.held_out[i]).collect(),
            ));
        }
        for (i, b) in setup.bad_data.iter().enumerate() {
            runs.push((
                format!("{} (learning through bad data)", b.name),
                es.iter().map(|e| &e.bad_data[i].learning).collect(),
            ));
        }
        for (name, rs) in runs {
            let worst = rs.iter().map(|r| r.speed_left_out_ticks).max().unwrap_or(0);
            if worst > 0 {
                parts.push(format!("{} {name}: {worst}", m.name));
            }
        }
    }
    let what = format!(
        "Speed tracking judges the controller's inverse, so it leaves out the ticks the safety \
         envelope shaped: a command it zeroed (a feed-forward-only run's position drifts, and can \
         reach a stroke end) and {} ticks after it. The height error keeps them.",
        setup.override_settle_ticks
    );
    if parts.is_empty() {
        format!("{what} No run had such ticks.")
    } else {
        format!("{what} Ticks left out (worst seed): {}.", parts.join("; "))
    }
}
