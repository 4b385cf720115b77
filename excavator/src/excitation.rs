//! Excitation signals for data collection (APRBS, Schroeder multisine) and the workspace guard
//! that keeps the cylinders off their end stops while they are excited.

use crate::kinematics::Kinematics;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use thiserror::Error;

/// Excitation signal, as written in a stack file (`kind = "aprbs"`, `"multisine"` or
/// `"staircase"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ExcitationConfig {
    /// Amplitude-modulated pseudo-random binary signal: random levels held for random times.
    Aprbs {
        /// Shortest hold [s] (≈ dominant time constant).
        hold_min: f64,
        /// Longest hold [s] (≈ 3–5 × dominant time constant).
        hold_max: f64,
        /// Levels are uniform in ±amplitude [%].
        amplitude: f64,
        /// Cylinders to excite (0 boom, 1 arm, 2 bucket), each with its own sequence.
        cylinders: Vec<usize>,
        /// Probability that a hold is at zero (rest segments) [0, 1).
        #[serde(default)]
        zero_probability: f64,
    },
    /// Schroeder-phased multisine on whole periods; several cylinders get interleaved
    /// harmonics so their signals are uncorrelated.
    Multisine {
        /// Lowest frequency [Hz].
        f_min: f64,
        /// Highest frequency [Hz].
        f_max: f64,
        /// Period [s]; the frequency grid is 1/period.
        period: f64,
        /// Peak amplitude [%].
        amplitude: f64,
        /// Cylinders to excite.
        cylinders: Vec<usize>,
    },
    /// Quasi-static staircase: the command ramps from 0 up through `levels` levels from `from`
    /// to `amplitude`, holding each, back down and to 0, then the same in the other direction.
    /// Slow, steady motions across the dead band's edge in both directions, at whatever poses
    /// the holds carry the cylinder to. Several cylinders are offset by a third of the cycle.
    Staircase {
        /// First level [%] (about the dead band's edge).
        from: f64,
        /// Last level [%].
        amplitude: f64,
        /// Levels from `from` to `amplitude` (≥ 2).
        levels: usize,
        /// Ramp between two levels [s].
        ramp_s: f64,
        /// Hold at each level [s].
        hold_s: f64,
        /// Cylinders to excite.
        cylinders: Vec<usize>,
    },
}

/// Longest multisine period [s]: the crest factor is scanned over one period.
pub const MAX_MULTISINE_PERIOD_S: f64 = 600.0;
/// Most harmonics of one multisine (all cylinders together).
pub const MAX_HARMONICS: usize = 1000;

/// The harmonics `k_lo..=k_hi` of a multisine band (frequencies k / period).
fn harmonics(f_min: f64, f_max: f64, period: f64) -> (usize, usize) {
    (
        (f_min * period).ceil().max(1.0) as usize,
        (f_max * period).floor() as usize,
    )
}

impl ExcitationConfig {
    /// The largest |command| the signal reaches [%]: its `amplitude` (the APRBS levels' bound,
    /// the multisine's peak, the staircase's last level).
    pub fn amplitude(&self) -> f64 {
        match self {
            ExcitationConfig::Aprbs { amplitude, .. }
            | ExcitationConfig::Multisine { amplitude, .. }
            | ExcitationConfig::Staircase { amplitude, .. } => *amplitude,
        }
    }

    /// The cylinders it excites (0 boom, 1 arm, 2 bucket), as written.
    pub fn cylinder_list(&self) -> &[usize] {
        match self {
            ExcitationConfig::Aprbs { cylinders, .. }
            | ExcitationConfig::Multisine { cylinders, .. }
            | ExcitationConfig::Staircase { cylinders, .. } => cylinders,
        }
    }

    /// The signal's kind as written in a stack file (`aprbs`, `multisine`, `staircase`).
    pub fn kind(&self) -> &'static str {
        match self {
            ExcitationConfig::Aprbs { .. } => "aprbs",
            ExcitationConfig::Multisine { .. } => "multisine",
            ExcitationConfig::Staircase { .. } => "staircase",
        }
    }

    /// Checks the settings for sample period `dt` without building the signal (what
    /// [`Excitation::new`] refuses, this refuses).
    pub fn validate(&self, dt: f64) -> Result<(), ExcitationError> {
        check_pos("dt", dt)?;
        match self {
            ExcitationConfig::Aprbs {
                hold_min,
                hold_max,
                amplitude,
                cylinders,
                zero_probability,
            } => {
                check_pos("hold_min", *hold_min)?;
                check_pos("hold_max", *hold_max)?;
                if hold_max < hold_min {
                    return Err(bad("hold_max", "must be >= hold_min"));
                }
                check_pos("amplitude", *amplitude)?;
                if *amplitude > 100.0 {
                    return Err(bad("amplitude", "must be <= 100 %"));
                }
                if !(0.0..1.0).contains(zero_probability) {
                    return Err(bad("zero_probability", "must be in [0, 1)"));
                }
                check_cylinders(cylinders)?;
            }
            ExcitationConfig::Multisine {
                f_min,
                f_max,
                period,
                amplitude,
                cylinders,
            } => {
                check_pos("f_min", *f_min)?;
                check_pos("f_max", *f_max)?;
                check_pos("period", *period)?;
                if f_min > f_max {
                    return Err(bad("f_min", "must not exceed f_max"));
                }
                // Building the signal scans one period for its peak, over every harmonic.
                if *period > MAX_MULTISINE_PERIOD_S {
                    return Err(bad(
                        "period",
                        format!("must be at most {MAX_MULTISINE_PERIOD_S} s"),
                    ));
                }
                check_pos("amplitude", *amplitude)?;
                if *amplitude > 100.0 {
                    return Err(bad("amplitude", "must be <= 100 %"));
                }
                if *f_max * dt >= 0.5 {
                    return Err(bad("f_max", "must be below the Nyquist frequency 1/(2 dt)"));
                }
                let on = check_cylinders(cylinders)?;
                let (k_lo, k_hi) = harmonics(*f_min, *f_max, *period);
                let n_on = on.iter().filter(|x| **x).count();
                if k_hi < k_lo + n_on - 1 {
                    return Err(bad(
                        "period",
                        "too short for the band: fewer harmonics than cylinders",
                    ));
                }
                if k_hi - k_lo + 1 > MAX_HARMONICS {
                    return Err(bad(
                        "period",
                        format!(
                            "(f_max − f_min) · period gives more than {MAX_HARMONICS} harmonics"
                        ),
                    ));
                }
            }
            ExcitationConfig::Staircase {
                from,
                amplitude,
                levels,
                ramp_s,
                hold_s,
                cylinders,
            } => {
                check_pos("from", *from)?;
                check_pos("amplitude", *amplitude)?;
                check_pos("ramp_s", *ramp_s)?;
                check_pos("hold_s", *hold_s)?;
                if *amplitude > 100.0 || amplitude < from {
                    return Err(bad("amplitude", "must be in [from, 100] %"));
                }
                if !(2..=100).contains(levels) {
                    return Err(bad("levels", "must be in [2, 100]"));
                }
                check_cylinders(cylinders)?;
            }
        }
        Ok(())
    }
}

/// Invalid excitation settings.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("excitation: invalid `{key}`: {reason}")]
pub struct ExcitationError {
    /// Field name.
    pub key: &'static str,
    /// Why.
    pub reason: String,
}

fn bad(key: &'static str, reason: impl Into<String>) -> ExcitationError {
    ExcitationError {
        key,
        reason: reason.into(),
    }
}

fn check_pos(key: &'static str, v: f64) -> Result<(), ExcitationError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(key, format!("must be a finite number > 0, got {v}")))
    }
}

fn check_cylinders(c: &[usize]) -> Result<[bool; 3], ExcitationError> {
    if c.is_empty() {
        return Err(bad("cylinders", "must name at least one cylinder"));
    }
    let mut on = [false; 3];
    for &i in c {
        if i > 2 {
            return Err(bad(
                "cylinders",
                format!("index {i} (0 boom, 1 arm, 2 bucket)"),
            ));
        }
        on[i] = true;
    }
    Ok(on)
}

#[derive(Debug, Clone)]
struct AprbsState {
    rng: ChaCha8Rng,
    level: [f64; 3],
    next: [f64; 3],
    last_t: f64,
}

#[derive(Debug, Clone)]
enum Signal {
    Aprbs {
        hold: (f64, f64),
        amplitude: f64,
        zero_p: f64,
        st: Box<AprbsState>,
    },
    Multisine {
        /// Per cylinder: (angular frequency, phase) of each harmonic.
        terms: [Vec<(f64, f64)>; 3],
        scale: [f64; 3],
    },
    Staircase {
        /// The level each step ramps to, one whole cycle.
        targets: Vec<f64>,
        ramp_s: f64,
        hold_s: f64,
    },
}

/// A running excitation signal (joystick percent per cylinder).
#[derive(Debug, Clone)]
pub struct Excitation {
    on: [bool; 3],
    seed: u64,
    signal: Signal,
}

impl Excitation {
    /// Build from its config; `dt` is the sample period (for the multisine crest factor).
    pub fn new(cfg: &ExcitationConfig, seed: u64, dt: f64) -> Result<Excitation, ExcitationError> {
        cfg.validate(dt)?;
        match cfg {
            ExcitationConfig::Aprbs {
                hold_min,
                hold_max,
                amplitude,
                cylinders,
                zero_probability,
            } => {
                let on = check_cylinders(cylinders)?;
                Ok(Excitation {
                    on,
                    seed,
                    signal: Signal::Aprbs {
                        hold: (*hold_min, *hold_max),
                        amplitude: *amplitude,
                        zero_p: *zero_probability,
                        st: Box::new(Self::aprbs_start(seed)),
                    },
                })
            }
            ExcitationConfig::Multisine {
                f_min,
                f_max,
                period,
                amplitude,
                cylinders,
            } => {
                let on = check_cylinders(cylinders)?;
                let (k_lo, k_hi) = harmonics(*f_min, *f_max, *period);
                let n_on = on.iter().filter(|x| **x).count();
                let mut terms: [Vec<(f64, f64)>; 3] = Default::default();
                let mut slot = 0;
                for (c, t) in terms.iter_mut().enumerate() {
                    if !on[c] {
                        continue;
                    }
                    let ks: Vec<usize> = (k_lo..=k_hi)
                        .filter(|k| (k - k_lo) % n_on == slot)
                        .collect();
                    let kk = ks.len() as f64;
                    *t = ks
                        .iter()
                        .enumerate()
                        .map(|(j, &k)| {
                            let j = (j + 1) as f64;
                            (2.0 * PI * k as f64 / period, -PI * j * (j - 1.0) / kk)
                        })
                        .collect();
                    slot += 1;
                }
                // Scale each cylinder so its peak over one period is `amplitude`.
                let mut scale = [0.0; 3];
                let n = (period / dt).ceil() as usize;
                for c in 0..3 {
                    if terms[c].is_empty() {
                        continue;
                    }
                    let peak = (0..n)
                        .map(|k| Self::sum(&terms[c], k as f64 * dt).abs())
                        .fold(0.0, f64::max);
                    scale[c] = if peak > 0.0 { amplitude / peak } else { 0.0 };
                }
                Ok(Excitation {
                    on,
                    seed,
                    signal: Signal::Multisine { terms, scale },
                })
            }
            ExcitationConfig::Staircase {
                from,
                amplitude,
                levels,
                ramp_s,
                hold_s,
                cylinders,
            } => {
                let on = check_cylinders(cylinders)?;
                let level = |j: usize| from + (amplitude - from) * j as f64 / (*levels - 1) as f64;
                let mut targets = Vec::with_capacity(4 * levels);
                for dir in [1.0, -1.0] {
                    let up = (0..*levels).map(level);
                    let down = (0..levels - 1).rev().map(level);
                    targets.extend(up.chain(down).map(|l| dir * l));
                    targets.push(0.0);
                }
                Ok(Excitation {
                    on,
                    seed,
                    signal: Signal::Staircase {
                        targets,
                        ramp_s: *ramp_s,
                        hold_s: *hold_s,
                    },
                })
            }
        }
    }

    fn aprbs_start(seed: u64) -> AprbsState {
        AprbsState {
            rng: ChaCha8Rng::seed_from_u64(seed),
            level: [0.0; 3],
            next: [0.0; 3],
            last_t: f64::NEG_INFINITY,
        }
    }

    fn sum(terms: &[(f64, f64)], t: f64) -> f64 {
        terms.iter().map(|(w, p)| (w * t + p).cos()).sum()
    }

    /// Command [%] at time `t` [s]. The APRBS is generated as time advances; going back in time
    /// regenerates it from the seed, so the signal is a pure function of (config, seed, t).
    pub fn sample(&mut self, t: f64) -> [f64; 3] {
        let t = if t.is_finite() { t } else { 0.0 };
        let on = self.on;
        match &mut self.signal {
            Signal::Aprbs {
                hold,
                amplitude,
                zero_p,
                st,
            } => {
                if t < st.last_t {
                    **st = Self::aprbs_start(self.seed);
                }
                st.last_t = t;
                let mut out = [0.0; 3];
                for c in 0..3 {
                    if !on[c] {
                        continue;
                    }
                    while st.next[c] <= t {
                        let h: f64 = st.rng.gen_range(hold.0..=hold.1);
                        let z: f64 = st.rng.gen();
                        let l: f64 = st.rng.gen_range(-1.0..=1.0);
                        st.level[c] = if z < *zero_p { 0.0 } else { l * *amplitude };
                        st.next[c] += h;
                    }
                    out[c] = st.level[c];
                }
                out
            }
            Signal::Multisine { terms, scale } => {
                let mut out = [0.0; 3];
                for c in 0..3 {
                    if on[c] {
                        out[c] = scale[c] * Self::sum(&terms[c], t);
                    }
                }
                out
            }
            Signal::Staircase {
                targets,
                ramp_s,
                hold_s,
            } => {
                let step = *ramp_s + *hold_s;
                let n = targets.len();
                let cycle = step * n as f64;
                let mut out = [0.0; 3];
                for c in 0..3 {
                    if !on[c] {
                        continue;
                    }
                    let tc = (t.max(0.0) + c as f64 * cycle / 3.0) % cycle;
                    let k = ((tc / step) as usize).min(n - 1);
                    let into = tc - k as f64 * step;
                    let (prev, next) = (targets[(k + n - 1) % n], targets[k]);
                    out[c] = if into < *ramp_s {
                        prev + (next - prev) * into / *ramp_s
                    } else {
                        next
                    };
                }
                out
            }
        }
    }

    /// Which cylinders are excited.
    pub fn cylinders(&self) -> [bool; 3] {
        self.on
    }
}

/// Keeps excited cylinders away from their end stops: within `margin` of an end and still driven
/// toward it, a cylinder is driven back at `return_percent` until it is `2·margin` inside.
#[derive(Debug, Clone)]
pub struct WorkspaceGuard {
    lo: [f64; 3],
    hi: [f64; 3],
    margin: f64,
    return_percent: f64,
    recovering: [f64; 3],
    interventions: u64,
}

impl WorkspaceGuard {
    /// Guard for the strokes of `kin` with `margin_m` [m] (clamped to a quarter stroke).
    pub fn new(kin: &Kinematics, margin_m: f64) -> Self {
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        let mut min_stroke = f64::INFINITY;
        for i in 0..3 {
            let (a, b) = kin.stroke(i);
            lo[i] = a;
            hi[i] = b;
            min_stroke = min_stroke.min(b - a);
        }
        let margin = if margin_m.is_finite() {
            margin_m.clamp(0.0, 0.25 * min_stroke)
        } else {
            0.1
        };
        WorkspaceGuard {
            lo,
            hi,
            margin,
            return_percent: 50.0,
            recovering: [0.0; 3],
            interventions: 0,
        }
    }

    /// Set the command used to drive a cylinder back [%] (must exceed the dead band).
    pub fn with_return_percent(mut self, u: f64) -> Self {
        if u.is_finite() {
            self.return_percent = u.abs().clamp(0.0, 100.0);
        }
        self
    }

    /// Filter excitation commands `u` [%] given measured lengths.
    pub fn filter(&mut self, s_measured: [f64; 3], u: [f64; 3]) -> [f64; 3] {
        let mut out = u;
        for i in 0..3 {
            let s = s_measured[i];
            if !s.is_finite() {
                // No valid position: do not move this cylinder.
                out[i] = 0.0;
                continue;
            }
            if self.recovering[i] > 0.0 && s >= self.lo[i] + 2.0 * self.margin {
                self.recovering[i] = 0.0;
            }
            if self.recovering[i] < 0.0 && s <= self.hi[i] - 2.0 * self.margin {
                self.recovering[i] = 0.0;
            }
            if self.recovering[i] == 0.0 {
                if s < self.lo[i] + self.margin && u[i] < 0.0 {
                    self.recovering[i] = 1.0;
                    self.interventions += 1;
                } else if s > self.hi[i] - self.margin && u[i] > 0.0 {
                    self.recovering[i] = -1.0;
                    self.interventions += 1;
                }
            }
            if self.recovering[i] != 0.0 {
                out[i] = self.recovering[i] * self.return_percent;
            }
        }
        out
    }

    /// Whether cylinder `i` is being driven back.
    pub fn active(&self, i: usize) -> bool {
        self.recovering.get(i).is_some_and(|r| *r != 0.0)
    }

    /// Number of interventions so far.
    pub fn interventions(&self) -> u64 {
        self.interventions
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::MachineDescription;

    fn aprbs() -> ExcitationConfig {
        ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 1.5,
            amplitude: 100.0,
            cylinders: vec![0, 2],
            zero_probability: 0.1,
        }
    }

    #[test]
    fn aprbs_is_seeded_and_piecewise_constant() {
        let mut a = Excitation::new(&aprbs(), 3, 0.01).unwrap();
        let mut b = Excitation::new(&aprbs(), 3, 0.01).unwrap();
        let mut c = Excitation::new(&aprbs(), 4, 0.01).unwrap();
        let xs: Vec<[f64; 3]> = (0..3000).map(|k| a.sample(k as f64 * 0.01)).collect();
        let ys: Vec<[f64; 3]> = (0..3000).map(|k| b.sample(k as f64 * 0.01)).collect();
        let zs: Vec<[f64; 3]> = (0..3000).map(|k| c.sample(k as f64 * 0.01)).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs, zs);
        assert!(xs.iter().all(|u| u[1] == 0.0 && u[0].abs() <= 100.0));
        let switches = xs.windows(2).filter(|w| w[0][0] != w[1][0]).count();
        // 30 s with mean hold 0.85 s → about 35 switches.
        assert!((15..=60).contains(&switches), "{switches}");
        // Rewinding regenerates the same signal.
        assert_eq!(a.sample(0.5), xs[50]);
    }

    #[test]
    fn the_accessors_say_what_the_stack_file_says() {
        let a = aprbs();
        assert_eq!(
            (a.amplitude(), a.cylinder_list(), a.kind()),
            (100.0, &[0, 2][..], "aprbs")
        );
        let m = ExcitationConfig::Multisine {
            f_min: 0.1,
            f_max: 1.0,
            period: 20.0,
            amplitude: 35.0,
            cylinders: vec![1],
        };
        assert_eq!(
            (m.amplitude(), m.cylinder_list(), m.kind()),
            (35.0, &[1][..], "multisine")
        );
        // The peak the signal reaches is the amplitude.
        let mut e = Excitation::new(&m, 0, 0.01).unwrap();
        let peak = (0..2000)
            .map(|k| e.sample(k as f64 * 0.01)[1].abs())
            .fold(0.0, f64::max);
        assert!((peak - m.amplitude()).abs() < 1e-9, "{peak}");
    }

    #[test]
    fn multisine_peak_and_independence() {
        let cfg = ExcitationConfig::Multisine {
            f_min: 0.05,
            f_max: 3.0,
            period: 20.0,
            amplitude: 80.0,
            cylinders: vec![0, 1],
        };
        let mut e = Excitation::new(&cfg, 0, 0.01).unwrap();
        let xs: Vec<[f64; 3]> = (0..2000).map(|k| e.sample(k as f64 * 0.01)).collect();
        let peak = xs.iter().map(|u| u[0].abs()).fold(0.0, f64::max);
        assert!((peak - 80.0).abs() < 1e-9);
        let (mut c01, mut c00, mut c11) = (0.0, 0.0, 0.0);
        for u in &xs {
            c01 += u[0] * u[1];
            c00 += u[0] * u[0];
            c11 += u[1] * u[1];
        }
        // Interleaved harmonics are orthogonal over a whole period.
        assert!((c01 / (c00 * c11).sqrt()).abs() < 1e-6);
        // Periodic.
        let later = e.sample(20.0 + 1.23);
        let now = e.sample(1.23);
        assert!((later[0] - now[0]).abs() < 1e-6);
    }

    #[test]
    fn staircase_ramps_holds_and_turns() {
        let cfg = ExcitationConfig::Staircase {
            from: 15.0,
            amplitude: 45.0,
            levels: 4,
            ramp_s: 1.0,
            hold_s: 2.0,
            cylinders: vec![0, 1],
        };
        let mut e = Excitation::new(&cfg, 0, 0.01).unwrap();
        // Step 0 ramps 0 → 15 in 1 s, then holds; step 1 ramps to 25.
        assert!((e.sample(0.5)[0] - 7.5).abs() < 1e-9);
        assert_eq!(e.sample(2.0)[0], 15.0);
        assert!((e.sample(3.5)[0] - 20.0).abs() < 1e-9);
        assert_eq!(e.sample(11.0)[0], 45.0);
        // 8 steps per direction (4 up, 3 down, 0): the other direction after 24 s.
        assert_eq!(e.sample(23.0)[0], 0.0);
        assert_eq!(e.sample(26.0)[0], -15.0);
        assert_eq!(e.sample(35.0)[0], -45.0);
        // Periodic over the 48 s cycle; the arm runs a third of a cycle ahead.
        assert_eq!(e.sample(48.0 + 26.0)[0], -15.0);
        assert_eq!(e.sample(10.0)[1], e.sample(26.0)[0]);
        assert_eq!(e.sample(10.0)[2], 0.0);
        let bad = ExcitationConfig::Staircase {
            from: 50.0,
            amplitude: 45.0,
            levels: 4,
            ramp_s: 1.0,
            hold_s: 2.0,
            cylinders: vec![0],
        };
        assert_eq!(Excitation::new(&bad, 0, 0.01).unwrap_err().key, "amplitude");
    }

    #[test]
    fn bad_excitation_is_refused() {
        let cfg = ExcitationConfig::Aprbs {
            hold_min: 1.0,
            hold_max: 0.5,
            amplitude: 50.0,
            cylinders: vec![0],
            zero_probability: 0.0,
        };
        assert_eq!(Excitation::new(&cfg, 0, 0.01).unwrap_err().key, "hold_max");
        let cfg = ExcitationConfig::Aprbs {
            hold_min: 0.2,
            hold_max: 0.5,
            amplitude: 50.0,
            cylinders: vec![3],
            zero_probability: 0.0,
        };
        assert_eq!(Excitation::new(&cfg, 0, 0.01).unwrap_err().key, "cylinders");
        let e = toml::from_str::<ExcitationConfig>("kind = \"aprbs\"\nhold_min = 0.2\nhold_max = 1\namplitude = 50\ncylinders = [0]\nholdmax = 2\n")
            .unwrap_err();
        assert!(e.to_string().contains("holdmax"));
    }

    #[test]
    fn guard_turns_back_at_the_ends() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let mut g = WorkspaceGuard::new(&kin, 0.08);
        let (lo, hi) = kin.stroke(0);
        let mid = 0.5 * (lo + hi);
        assert_eq!(g.filter([mid; 3], [-60.0, 10.0, 0.0]), [-60.0, 10.0, 0.0]);
        let s = [lo + 0.05, mid, mid];
        assert_eq!(g.filter(s, [-60.0, 0.0, 0.0])[0], 50.0);
        // Keeps recovering until 2·margin inside, even if the excitation says otherwise.
        assert_eq!(g.filter([lo + 0.12, mid, mid], [-60.0, 0.0, 0.0])[0], 50.0);
        assert_eq!(g.filter([lo + 0.17, mid, mid], [-60.0, 0.0, 0.0])[0], -60.0);
        // Moving away from the end is allowed.
        let s = [hi - 0.01, mid, mid];
        assert_eq!(g.filter(s, [-30.0, 0.0, 0.0])[0], -30.0);
        assert_eq!(g.filter(s, [30.0, 0.0, 0.0])[0], -50.0);
        assert_eq!(g.interventions(), 2);
    }

    /// Fuzz finding (`stack_mutations` with the exciter's construction): `period = 1e308`
    /// passed the checks and building the signal collected ~usize::MAX harmonics (the test
    /// process was killed for its memory).
    #[test]
    fn multisine_period_and_band_are_bounded() {
        let ms = |f_min, f_max, period| ExcitationConfig::Multisine {
            f_min,
            f_max,
            period,
            amplitude: 80.0,
            cylinders: vec![0, 1, 2],
        };
        let key = |c: ExcitationConfig| c.validate(0.01).unwrap_err().key;
        assert_eq!(key(ms(0.05, 2.0, 1e308)), "period");
        assert_eq!(key(ms(0.05, 40.0, 600.0)), "period", "too many harmonics");
        assert_eq!(key(ms(1e308, 2.0, 40.0)), "f_min");
        assert!(Excitation::new(&ms(0.05, 2.0, 1e308), 0, 0.01).is_err());
        assert!(Excitation::new(&ms(0.05, 2.0, 40.0), 0, 0.01).is_ok());
    }
}
