//! Inverse-model samples from a recording: features (speed, acceleration, Δp_sys) at tick k,
//! estimated offline with the zero-phase filters of `excavator` (no lag), against the command of
//! tick k − d. One definition for training (`xcav train`) and for model accuracy
//! (`xcav evaluate`).

use anyhow::{bail, Result};
use excavator::estimation::{zero_phase_derivatives, zero_phase_lowpass};
use shm_types::N_CYLINDERS;
use xcav_recorder::Recording;

/// Per-recording signals on a common tick grid.
pub struct Signals {
    v: [Vec<f64>; N_CYLINDERS],
    a: [Vec<f64>; N_CYLINDERS],
    dp: Vec<f64>,
    u: [Vec<Option<f64>>; N_CYLINDERS],
}

pub fn signals(rec: &Recording, file: &str) -> Result<(Signals, f64)> {
    let n = rec.states.len();
    if n < 200 {
        bail!("{file}: only {n} plant states; a training run needs at least 200");
    }
    if rec
        .states
        .windows(2)
        .any(|w| w[1].header.tick != w[0].header.tick + 1)
    {
        bail!("{file}: topic `xcav/plant/state` has gaps; record in lockstep mode for training");
    }
    let dt = (rec.states[n - 1].time_s - rec.states[0].time_s) / (n - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        bail!("{file}: topic `xcav/plant/state`: field `time_s` does not increase");
    }
    let tick0 = rec.states[0].header.tick;
    let mut v: [Vec<f64>; N_CYLINDERS] = Default::default();
    let mut a: [Vec<f64>; N_CYLINDERS] = Default::default();
    let mut u: [Vec<Option<f64>>; N_CYLINDERS] = Default::default();
    for c in 0..N_CYLINDERS {
        let s: Vec<f64> = rec.states.iter().map(|st| st.s[c]).collect();
        let (vc, ac) = zero_phase_derivatives(&s, dt, 4.0);
        v[c] = vc;
        a[c] = ac;
        u[c] = vec![None; n];
        for cmd in &rec.commands[c] {
            if let Some(i) = cmd
                .header
                .tick
                .checked_sub(tick0)
                .map(|i| i as usize)
                .filter(|i| *i < n)
            {
                u[c][i] = Some(cmd.u);
            }
        }
    }
    let dp_raw: Vec<f64> = rec.states.iter().map(|st| st.dp_sys).collect();
    let dp = zero_phase_lowpass(&dp_raw, dt, 4.0);
    Ok((Signals { v, a, dp, u }, dt))
}

/// Dead time in ticks: the shift that best correlates command and speed.
pub fn delay_ticks(sig: &[Signals], c: usize, min_speed: f64) -> usize {
    let mut best = (0, f64::MIN);
    for d in 0..=30 {
        let (mut suv, mut suu, mut svv) = (0.0, 0.0, 0.0);
        for s in sig {
            for k in d..s.dp.len() {
                let v = s.v[c][k];
                if let Some(u) = s.u[c][k - d].filter(|_| v.abs() >= min_speed) {
                    suv += u * v;
                    suu += u * u;
                    svv += v * v;
                }
            }
        }
        let r = suv / (suu * svv).sqrt().max(1e-300);
        if r > best.1 {
            best = (d, r);
        }
    }
    best.0
}

/// Calls `sink(k, features, u)` for every usable sample of cylinder `c`: the command of tick
/// k − `delay` and the features named by `inputs` at tick k, where the cylinder moves at least
/// `min_speed` (standing still, as in the dead band, the command is ambiguous).
pub fn for_each_sample<E>(
    sig: &Signals,
    c: usize,
    inputs: &[String],
    delay: usize,
    min_speed: f64,
    mut sink: impl FnMut(usize, &[f64], f64) -> Result<(), E>,
) -> Result<()>
where
    anyhow::Error: From<E>,
{
    let mut x = [0.0; 4];
    let n = inputs.len().min(x.len());
    for k in delay..sig.dp.len() {
        let Some(u) = sig.u[c][k - delay] else {
            continue;
        };
        if sig.v[c][k].abs() < min_speed {
            continue;
        }
        for (xi, name) in x.iter_mut().zip(inputs) {
            *xi = match name.as_str() {
                "speed" => sig.v[c][k],
                "acceleration" => sig.a[c][k],
                "dp_sys" => sig.dp[k],
                other => bail!("unknown model feature `{other}`"),
            };
        }
        sink(k, &x[..n], u)?;
    }
    Ok(())
}
