//! Inverse-model samples from a recording: features (speed, acceleration, Δp_sys) at tick k
//! against the command of tick k − d, as `excavator::features` defines them. One definition for
//! training (`xcav train`) and for model accuracy (`xcav evaluate`); features are either
//! estimated from the sensors with the pipeline's smoother (centred, no lag) or, on the
//! simulator, the plant's true values.

use anyhow::{bail, Context, Result};
use excavator::Smoother;
use shm_types::{ENVELOPE_ZEROED, N_CYLINDERS};
use xcav_recorder::Recording;

/// Per-recording signals on a common tick grid.
pub struct Signals {
    v: [Vec<f64>; N_CYLINDERS],
    a: [Vec<f64>; N_CYLINDERS],
    dp: [Vec<f64>; N_CYLINDERS],
    u: [Vec<Option<f64>>; N_CYLINDERS],
}

/// Where the features come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Features {
    /// Estimated from the sensors with a centred smoother of this half-width per cylinder.
    Smoothed([usize; N_CYLINDERS]),
    /// The simulator's true speed, acceleration and Δp_sys (`xcav/plant/truth`).
    Truth,
}

fn check_grid(rec: &Recording, file: &str) -> Result<f64> {
    let n = rec.states.len();
    if n < 200 {
        bail!("{file}: only {n} plant states; a training run needs at least 200");
    }
    if rec
        .states
        .windows(2)
        .any(|w| w[0].header.tick.checked_add(1) != Some(w[1].header.tick))
    {
        bail!("{file}: topic `xcav/plant/state` has gaps; record in lockstep mode for training");
    }
    let dt = (rec.states[n - 1].time_s - rec.states[0].time_s) / (n - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        bail!("{file}: topic `xcav/plant/state`: field `time_s` does not increase");
    }
    Ok(dt)
}

/// The signals of a recording with features from `features`; returns them and the period [s].
pub fn signals(rec: &Recording, file: &str, features: Features) -> Result<(Signals, f64)> {
    let dt = check_grid(rec, file)?;
    let n = rec.states.len();
    let tick0 = rec.states[0].header.tick;
    let mut sig = Signals {
        v: Default::default(),
        a: Default::default(),
        dp: Default::default(),
        u: Default::default(),
    };
    match features {
        Features::Smoothed(windows) => {
            let dp_raw: Vec<f64> = rec.states.iter().map(|st| st.dp_sys).collect();
            for (c, &window) in windows.iter().enumerate() {
                let sm = Smoother::new(window, dt)
                    .with_context(|| format!("{file}: cylinder {c}: smoother"))?;
                let s: Vec<f64> = rec.states.iter().map(|st| st.s[c]).collect();
                let out = sm.smooth(&s);
                sig.v[c] = out.v;
                sig.a[c] = out.a;
                sig.dp[c] = sm.smooth(&dp_raw).s;
            }
        }
        Features::Truth => {
            if rec.truths.len() != n
                || rec
                    .truths
                    .iter()
                    .zip(&rec.states)
                    .any(|(t, s)| t.header.tick != s.header.tick)
            {
                bail!(
                    "{file}: topic `xcav/plant/truth` does not match `xcav/plant/state` tick for tick \
                     (true features exist only on the simulator)"
                );
            }
            for c in 0..N_CYLINDERS {
                sig.v[c] = rec.truths.iter().map(|t| t.v[c]).collect();
                sig.a[c] = rec.truths.iter().map(|t| t.a[c]).collect();
                sig.dp[c] = rec.truths.iter().map(|t| t.dp_sys).collect();
            }
        }
    }
    // A non-finite feature (a bad reading, or one the smoother overflows on) is named here,
    // not turned into NaN samples downstream.
    for c in 0..N_CYLINDERS {
        for (what, x) in [
            ("speed", &sig.v[c]),
            ("acceleration", &sig.a[c]),
            ("dp_sys", &sig.dp[c]),
        ] {
            if let Some(k) = x.iter().position(|x| !x.is_finite()) {
                let topic = match features {
                    Features::Truth => "xcav/plant/truth",
                    Features::Smoothed(_) => "xcav/plant/state",
                };
                bail!(
                    "{file}: topic `{topic}`: the {what} of cylinder {c} at tick {} is not finite \
                     ({})",
                    rec.states[k].header.tick,
                    x[k]
                );
            }
        }
    }
    for c in 0..N_CYLINDERS {
        sig.u[c] = vec![None; n];
        // A non-finite command is no command a plant applies (it applies 0 and flags it); one
        // the safety envelope zeroed is a stop nobody chose (the learner skips it too).
        for cmd in rec.commands[c]
            .iter()
            .filter(|m| m.u.is_finite() && m.envelope & ENVELOPE_ZEROED == 0)
        {
            if let Some(i) = cmd
                .header
                .tick
                .checked_sub(tick0)
                .map(|i| i as usize)
                .filter(|i| *i < n)
            {
                sig.u[c][i] = Some(cmd.u);
            }
        }
    }
    Ok((sig, dt))
}

/// Dead time in ticks: the shift that best correlates command and speed.
pub fn delay_ticks(sig: &[Signals], c: usize, min_speed: f64) -> usize {
    let mut best = (0, f64::MIN);
    for d in 0..=30 {
        let (mut suv, mut suu, mut svv) = (0.0, 0.0, 0.0);
        for s in sig {
            for k in d..s.v[c].len() {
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
    for k in delay..sig.v[c].len() {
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
                "dp_sys" => sig.dp[c][k],
                other => bail!("unknown model feature `{other}`"),
            };
        }
        sink(k, &x[..n], u)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{Command, PlantState, PlantTruth};

    const N: usize = 300;
    const DT: f64 = 0.01;

    /// A recording with known truth: cylinder 0 moves at v(k) = 0.02·sin(k/20) m/s (so it stands
    /// still twice), its position is the exact integral, Δp_sys = 20 + k/100 bar, and the
    /// command of tick k is u = k / 10 %.
    fn recording() -> Recording {
        let v = |k: usize| 0.02 * (k as f64 / 20.0).sin();
        let mut rec = Recording::default();
        // ∫ 0.02·sin(t / (20·DT)) dt = 0.4·DT·(1 − cos(t / (20·DT))).
        let s = |k: usize| 2.0 + 0.4 * DT * (1.0 - (k as f64 / 20.0).cos());
        for k in 0..N {
            let mut st = PlantState::default();
            st.header.tick = k as u64;
            st.time_s = k as f64 * DT;
            st.s = [s(k), 2.0, 2.0];
            st.dp_sys = 20.0 + k as f64 / 100.0;
            rec.states.push(st);
            let mut tr = PlantTruth::default();
            tr.header.tick = k as u64;
            tr.v = [v(k), 0.0, 0.0];
            tr.a = [0.02 / (20.0 * DT) * (k as f64 / 20.0).cos(), 0.0, 0.0];
            tr.dp_sys = st.dp_sys;
            rec.truths.push(tr);
            let mut cmd = Command::default();
            cmd.header.tick = k as u64;
            cmd.u = k as f64 / 10.0;
            rec.commands[0].push(cmd);
        }
        rec
    }

    fn inputs() -> Vec<String> {
        ["speed", "acceleration", "dp_sys"]
            .map(String::from)
            .to_vec()
    }

    #[test]
    fn true_features_pair_tick_k_with_the_command_of_k_minus_d() {
        let rec = recording();
        let (sig, dt) = signals(&rec, "synthetic", Features::Truth).unwrap();
        assert!((dt - DT).abs() < 1e-12);
        let (delay, min_speed) = (3, 0.01);
        let mut seen = Vec::new();
        for_each_sample(&sig, 0, &inputs(), delay, min_speed, |k, x, u| {
            let t = &rec.truths[k];
            assert_eq!(x, &[t.v[0], t.a[0], t.dp_sys][..], "tick {k}");
            assert_eq!(
                u,
                (k - delay) as f64 / 10.0,
                "tick {k}: the command of k − d"
            );
            seen.push(k);
            Ok::<(), anyhow::Error>(())
        })
        .unwrap();
        // Exactly the ticks from d on where |v| ≥ min_speed.
        let expected: Vec<usize> = (delay..N)
            .filter(|&k| rec.truths[k].v[0].abs() >= min_speed)
            .collect();
        assert_eq!(seen, expected);
        assert!(seen.len() > 100 && seen.len() < N - delay, "{}", seen.len());
    }

    #[test]
    fn smoothed_features_recover_a_known_motion() {
        let rec = recording();
        let window = 10;
        let (sig, _) = signals(&rec, "synthetic", Features::Smoothed([window; 3])).unwrap();
        // Away from the ends the centred cubic smoother follows the slow sine up to its fifth
        // derivative, Δp_sys (linear) exactly.
        let mut worst = 0.0f64;
        for k in 2 * window..N - 2 * window {
            let t = &rec.truths[k];
            worst = worst.max((sig.v[0][k] - t.v[0]).abs());
            assert!((sig.dp[0][k] - t.dp_sys).abs() < 1e-9, "tick {k}");
        }
        // Measured 1.4e-6 m/s against an amplitude of 0.02 m/s.
        assert!(worst < 4e-6, "worst speed error {worst} m/s");
    }

    #[test]
    fn a_recording_with_a_gap_or_no_truth_is_refused_naming_it() {
        let mut rec = recording();
        rec.truths.pop();
        let e = signals(&rec, "f.mcap", Features::Truth)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("f.mcap") && e.contains("xcav/plant/truth"),
            "{e}"
        );
        rec.states.remove(100);
        let e = signals(&rec, "f.mcap", Features::Smoothed([10; 3]))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("has gaps"), "{e}");
    }

    /// `tick + 1` overflowed at u64::MAX (in a release build it wrapped to 0, so a recording
    /// whose ticks jump from u64::MAX to 0 passed as gap-free): it is a gap.
    #[test]
    fn ticks_that_wrap_at_u64_max_are_a_gap_not_an_overflow() {
        let mut rec = recording();
        let base = u64::MAX - 150;
        for (k, st) in rec.states.iter_mut().enumerate() {
            st.header.tick = base.wrapping_add(k as u64);
        }
        let e = signals(&rec, "f.mcap", Features::Smoothed([10; 3]))
            .err()
            .expect("refused")
            .to_string();
        assert!(e.contains("has gaps"), "{e}");
        // Up to u64::MAX itself the grid is fine.
        rec.states.truncate(151);
        for (k, st) in rec.states.iter_mut().enumerate() {
            st.header.tick = u64::MAX - 150 + k as u64;
        }
        assert!(check_grid(&rec, "f.mcap").is_err(), "fewer than 200 states");
        let mut long = recording();
        for (k, st) in long.states.iter_mut().enumerate() {
            st.header.tick = u64::MAX - (N as u64 - 1) + k as u64;
        }
        assert_eq!(long.states.last().map(|s| s.header.tick), Some(u64::MAX));
        check_grid(&long, "f.mcap").expect("contiguous up to u64::MAX");
    }
}
