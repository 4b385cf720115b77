//! The figures of `xcav evaluate`, after the paper's: speed tracking of the golden sample and
//! the similar machine (Figs. 5–7), the height error during learning (Fig. 8), and the boom's
//! inverse (command against speed).

use std::path::{Path, PathBuf};

use anyhow::Result;
use excavator::{FeaturePipeline, Plant};
use shm_types::{cylinder_name, N_CYLINDERS};
use xcav_controller::inverse::{DeadBandGap, BRIDGE_WIDTH};
use xcav_plot::{render_panels_png, render_png, Chart, Series, Style};

use super::score::Traces;
use super::Evaluation;

const WIDTH: u32 = 1200;
const PANEL: u32 = 330;

fn line(name: &str, points: Vec<(f64, f64)>, style: Style) -> Series {
    Series {
        name: name.into(),
        points,
        style,
    }
}

/// Desired against measured speed per cylinder, one panel each [mm/s].
fn speeds(title: &str, tr: &Traces) -> Vec<Chart> {
    (0..N_CYLINDERS)
        .map(|c| Chart {
            title: format!("{title}: {}", cylinder_name(c)),
            x_label: "t [s]".into(),
            y_label: "cylinder speed [mm/s]".into(),
            series: vec![
                line(
                    "desired v_R",
                    tr.t.iter()
                        .zip(&tr.v_ref[c])
                        .map(|(t, v)| (*t, 1e3 * v))
                        .collect(),
                    Style::Dashed,
                ),
                line(
                    "measured v (true)",
                    tr.t.iter()
                        .zip(&tr.v[c])
                        .map(|(t, v)| (*t, 1e3 * v))
                        .collect(),
                    Style::Line,
                ),
            ],
            ..Chart::default()
        })
        .collect()
}

/// Writes every figure into `dir`; returns the files.
pub fn draw(evals: &[Evaluation], dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    // The first seed of each machine stands for it.
    let first = |name: &str| evals.iter().find(|e| e.machine == name);
    let mut panels = |file: &str, charts: Vec<Chart>| -> Result<()> {
        if charts.is_empty() {
            return Ok(());
        }
        let path = dir.join(file);
        let h = PANEL * charts.len() as u32;
        render_panels_png(&charts, &path, WIDTH, h)?;
        out.push(path);
        Ok(())
    };
    if let Some(g) = first("golden") {
        panels(
            "fig5-golden-fixed.png",
            speeds(
                &format!(
                    "golden sample, normal mode, fixed weights (seed {})",
                    g.seed
                ),
                &g.fixed.traces,
            ),
        )?;
    }
    if let Some(p) = first("similar") {
        panels(
            "fig6-similar-fixed.png",
            speeds(
                &format!(
                    "similar machine, power mode, fixed weights (seed {})",
                    p.seed
                ),
                &p.fixed.traces,
            ),
        )?;
        panels(
            "fig7-similar-learning.png",
            speeds(
                &format!("similar machine, power mode, learning (seed {})", p.seed),
                &p.learning.traces,
            ),
        )?;
    }
    let mut machines: Vec<&str> = Vec::new();
    for e in evals {
        if !machines.contains(&e.machine.as_str()) {
            machines.push(&e.machine);
        }
    }
    let height: Vec<Chart> = machines
        .iter()
        .filter_map(|m| first(m))
        .map(|e| Chart {
            title: format!(
                "height error during learning: {} (seed {})",
                e.machine, e.seed
            ),
            x_label: "t [s]".into(),
            y_label: "z_TCP − z_ref [cm]".into(),
            series: vec![
                line(
                    "learning, feedback",
                    zip_cm(&e.learning_fb.traces),
                    Style::Line,
                ),
                line("fixed, feedback", zip_cm(&e.fixed_fb.traces), Style::Dashed),
            ],
            ..Chart::default()
        })
        .collect();
    panels("fig8-height-error.png", height)?;
    if let Some(p) = first("similar") {
        let path = dir.join("boom-inverse.png");
        render_png(&boom_inverse(p)?, &path, WIDTH, 800)?;
        out.push(path);
    }
    Ok(out)
}

fn zip_cm(tr: &Traces) -> Vec<(f64, f64)> {
    tr.t.iter()
        .zip(&tr.e_z)
        .map(|(t, e)| (*t, 100.0 * e))
        .collect()
}

/// The boom's inverse on the similar machine: recorded commands against the true speed
/// (learning run), the golden and adapted models as the controller commands them (the network
/// outside the dead band's bridged stretch, the bridge inside it:
/// `xcav_controller::inverse`) along the speed axis at a = 0 and the run's median Δp_sys, the
/// adapted network alone where the bridge replaces it, and the plant's true static inverse at
/// the run's median pose (simulator only: it reads the unit's hidden parameters).
fn boom_inverse(e: &Evaluation) -> Result<Chart> {
    let [golden, adapted] = &e.models;
    let pipeline = FeaturePipeline::from_metadata(golden[0].metadata())?;
    let sc = &e.learning_run;
    let samples = sc.speed_command_pairs(0, pipeline.delay_ticks);
    let dp_med = median(sc.recording().states.iter().map(|s| s.dp_sys)).unwrap_or(0.0);
    let (lo, hi) = samples.iter().fold((0.0f64, 0.0f64), |(lo, hi), (v, _)| {
        (lo.min(*v), hi.max(*v))
    });
    let features = |m: &lomonet::Lmn, v: f64| -> Vec<f64> {
        m.feature_names()
            .iter()
            .map(|n| match n.as_str() {
                "speed" => v,
                "dp_sys" => dp_med,
                _ => 0.0,
            })
            .collect()
    };
    let speeds = |lo: f64, hi: f64| (0..=400).map(move |i| lo + (hi - lo) * f64::from(i) / 400.0);
    // As the controller commands: the bridge inside the stretch, the network outside it.
    let commanded = |m: &lomonet::Lmn| -> Vec<(f64, f64)> {
        let gap = DeadBandGap::of(m, pipeline.min_speed);
        speeds(lo, hi)
            .map(|v| {
                let x = features(m, v);
                let u = gap.map_or_else(|| m.predict(&x), |g| g.command(m, &x));
                (1e3 * v, u)
            })
            .collect()
    };
    // The network alone over the bridged stretch: what the bridge replaces.
    let w = BRIDGE_WIDTH * pipeline.min_speed;
    let unbridged: Vec<(f64, f64)> = speeds(lo.max(-w), hi.min(w))
        .map(|v| (1e3 * v, adapted[0].predict(&features(&adapted[0], v))))
        .collect();
    let truth = true_inverse(e, 0, lo, hi)?;
    Ok(Chart {
        title: format!(
            "boom inverse, similar machine (seed {}): command against speed (a = 0, Δp_sys = {dp_med:.1} bar)",
            e.seed
        ),
        x_label: "boom speed [mm/s]".into(),
        y_label: "command u [%]".into(),
        series: vec![
            line(
                "recorded u(k − d) vs true v(k), learning run",
                samples.iter().map(|(v, u)| (1e3 * v, *u)).collect(),
                Style::Points,
            ),
            line(
                "plant's true static inverse (median pose, boom alone)",
                truth,
                Style::Line,
            ),
            line(
                "golden-sample model, as commanded (bridged)",
                commanded(&golden[0]),
                Style::Dashed,
            ),
            line(
                "adapted model, as commanded (bridged)",
                commanded(&adapted[0]),
                Style::Line,
            ),
            line(
                "adapted network alone where the bridge replaces it",
                unbridged,
                Style::Dashed,
            ),
        ],
        ..Chart::default()
    })
}

/// The simulated unit's steady command-to-speed map of cylinder `c`, swept over the whole
/// command range at the median pose of the learning run's tracking phase, as (speed [mm/s],
/// command [%]) points within the plotted speed range `lo..=hi` [m/s]. Inside the dead band it
/// is a vertical line at 0.
fn true_inverse(e: &Evaluation, c: usize, lo: f64, hi: f64) -> Result<Vec<(f64, f64)>> {
    let machine = e.spec.machine()?;
    let plant = Plant::with_seeds(&machine, e.spec.mode, e.spec.tolerance_seed, 0, true)?;
    let truths = &e.learning_run.recording().truths;
    let pose: [f64; N_CYLINDERS] =
        std::array::from_fn(|i| median(truths.iter().map(|t| t.s[i])).unwrap_or(f64::NAN));
    if pose.iter().any(|x| !x.is_finite()) {
        anyhow::bail!("{}: no plant truth recorded", e.learning_run.file());
    }
    Ok((-400..=400)
        .map(|k| {
            let u = k as f64 / 4.0;
            (plant.steady_speed(c, u, pose), u)
        })
        .filter(|(v, _)| (lo..=hi).contains(v))
        .map(|(v, u)| (1e3 * v, u))
        .collect())
}

/// The median of the finite values, if there are any.
fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}
