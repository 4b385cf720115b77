//! The per-cylinder learning step (allocation free after construction).

use excavator::{FeaturePipeline, FixedLagSmoother, SensorRanges};
use lomonet::{Lmn, LmnError, LocalRls, RlsConfig, WeightsFile};
use shm_types::{Command, MAX_FEATURES, MAX_WEIGHT_PARAMS};
use xcav_controller::Feature;

use crate::guard::{RollbackGuard, Verdict};

/// Length of the command history ring (ticks); must exceed dead time + smoother lag.
const HISTORY: usize = 512;

/// Why a sample was or was not learned from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// Used for an RLS update.
    Learned,
    /// No command recorded for the aligned tick (start-up, lost sample).
    NoCommand,
    /// The cylinder (nearly) stands still, as inside the dead band: u is ambiguous there.
    DeadBand,
    /// The command was saturated: the speed it produced says little about u.
    Saturated,
    /// A feature outside the training box: the partition does not cover it.
    OutsideBox,
    /// A non-finite value.
    NonFinite,
    /// Learning is switched off.
    Disabled,
    /// Kept out of the update for the rollback guard's scoring.
    HeldOut,
    /// The safety envelope replaced the command by 0 (`ENVELOPE_ZEROED`): an abrupt stop the
    /// controller did not choose, whose transient the static inverse does not describe.
    Envelope,
    /// A reading outside the machine's sensor ranges, a position that jumped faster than a
    /// cylinder moves (`sensors.max_speed_m_s`), or a tick that went backwards.
    Implausible,
}

/// Counts of gate decisions.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    /// Samples learned from.
    pub learned: u64,
    /// Samples refused for any reason.
    pub refused: u64,
}

/// Online learner of one cylinder.
pub struct CylinderLearner {
    cylinder: usize,
    rls: LocalRls,
    /// Fixed-lag smoother of the position: v and a of the tick `lag` back, exactly as the
    /// offline evaluation computes them (the learner is off the critical path, so the lag is
    /// free and buys the low-noise features that keep RLS unbiased).
    smoother: FixedLagSmoother,
    /// The same smoother on Δp_sys, so all features refer to one instant.
    dp_smoother: FixedLagSmoother,
    features: [Feature; MAX_FEATURES],
    n_features: usize,
    u_ring: [f64; HISTORY],
    tick_ring: [u64; HISTORY],
    /// Whether the envelope zeroed the command of that tick.
    zeroed_ring: [bool; HISTORY],
    align_ticks: u64,
    min_speed: f64,
    enabled: bool,
    guard: Option<RollbackGuard>,
    /// The machine's sensor ranges, and the last plausible position reading with its tick.
    ranges: SensorRanges,
    period_s: f64,
    last: Option<(u64, f64)>,
    counts: GateCounts,
}

impl CylinderLearner {
    /// A learner for `model`, sampled every `period_s`; the feature pipeline (dead time,
    /// smoother window, speed gate) comes from the model's metadata.
    /// With `guard`, weights are published only when the rollback guard accepts them
    /// ([`crate::guard`]). Readings outside `ranges` are never learned from.
    pub fn new(
        cylinder: usize,
        model: Lmn,
        rls: RlsConfig,
        period_s: f64,
        ranges: SensorRanges,
        enabled: bool,
        guard: bool,
    ) -> Result<Self, LmnError> {
        let pipeline = FeaturePipeline::from_metadata(model.metadata())
            .map_err(|e| LmnError::config("metadata", e.to_string()))?;
        let smoother = pipeline
            .smoother(period_s)
            .map_err(|e| LmnError::config("metadata.smoother_half_window", e.to_string()))?;
        let align = pipeline.delay_ticks + smoother.half_window();
        if align >= HISTORY {
            return Err(LmnError::config(
                "metadata.delay_ticks",
                format!(
                    "dead time + smoother lag = {align} ticks; the learner keeps {HISTORY} ticks of commands"
                ),
            ));
        }
        let smoother = FixedLagSmoother::new(smoother);
        let dp_smoother = smoother.clone();
        // What the weights message carries (the controller refuses the same models).
        if model.n_features() > MAX_FEATURES || model.n_params() > MAX_WEIGHT_PARAMS {
            return Err(LmnError::config(
                "inputs",
                format!(
                    "{} features; the wire carries at most {MAX_FEATURES} and \
                     {MAX_WEIGHT_PARAMS} parameters per local model",
                    model.n_features()
                ),
            ));
        }
        let mut features = [Feature::Speed; MAX_FEATURES];
        for (slot, name) in features.iter_mut().zip(model.feature_names()) {
            *slot = Feature::from_name(name)
                .ok_or_else(|| LmnError::config("inputs", format!("unknown feature `{name}`")))?;
        }
        let n_features = model.n_features().min(MAX_FEATURES);
        Ok(Self {
            cylinder,
            rls: LocalRls::new(&model, rls)?,
            guard: guard.then(|| RollbackGuard::new(&model)),
            ranges,
            period_s,
            last: None,
            smoother,
            dp_smoother,
            features,
            n_features,
            u_ring: [0.0; HISTORY],
            tick_ring: [u64::MAX; HISTORY],
            zeroed_ring: [false; HISTORY],
            align_ticks: align as u64,
            min_speed: pipeline.min_speed,
            enabled,
            counts: GateCounts::default(),
        })
    }

    /// Records the command this cylinder received for its tick; a non-finite or
    /// out-of-range one is not a command any plant applies, and is left out.
    pub fn record_command(&mut self, cmd: &Command) {
        if !(cmd.u.is_finite() && cmd.u.abs() <= 100.0) {
            return;
        }
        let i = (cmd.header.tick % HISTORY as u64) as usize;
        self.u_ring[i] = cmd.u;
        self.tick_ring[i] = cmd.header.tick;
        self.zeroed_ring[i] = cmd.envelope & shm_types::ENVELOPE_ZEROED != 0;
    }

    /// Processes the measurement of tick `tick`: smooths, aligns, gates and maybe updates. The
    /// features it learns from are those of tick `tick − lag`.
    pub fn step(&mut self, tick: u64, s: f64, dp_sys: f64) -> Gate {
        let broken = if !(s.is_finite() && dp_sys.is_finite()) {
            Some(Gate::NonFinite)
        } else {
            let last = match self.last {
                Some((k, _)) if tick <= k => None,
                Some((k, s_last)) => Some((s_last, (tick - k) as f64 * self.period_s)),
                None => None,
            };
            let backwards = matches!(self.last, Some((k, _)) if tick <= k);
            let check = self
                .ranges
                .check_length(self.cylinder, s, last)
                .and_then(|()| self.ranges.check_pressure_difference("dp_sys", dp_sys));
            (backwards || check.is_err()).then_some(Gate::Implausible)
        };
        if let Some(gate) = broken {
            // A broken reading must not reach the smoother windows; both restart, and the next
            // plausible reading starts a new baseline.
            self.smoother.reset();
            self.dp_smoother.reset();
            self.last = None;
            self.counts.refused += 1;
            return gate;
        }
        self.last = Some((tick, s));
        let est = self.smoother.update(s);
        let dp = self.dp_smoother.update(dp_sys);
        let gate = match (est, dp) {
            (Some((_, v, a)), Some((dp, _, _))) => self.gate_and_learn(tick, v, a, dp),
            // The window is filling (start-up, after a broken reading).
            _ => Gate::NoCommand,
        };
        if gate == Gate::Learned {
            self.counts.learned += 1;
        } else {
            self.counts.refused += 1;
        }
        gate
    }

    fn gate_and_learn(&mut self, tick: u64, v: f64, a: f64, dp: f64) -> Gate {
        if !self.enabled {
            return Gate::Disabled;
        }
        let Some(j) = tick.checked_sub(self.align_ticks) else {
            return Gate::NoCommand;
        };
        let ji = (j % HISTORY as u64) as usize;
        if self.tick_ring[ji] != j {
            return Gate::NoCommand;
        }
        if self.zeroed_ring[ji] {
            return Gate::Envelope;
        }
        let u = self.u_ring[ji];
        if !(u.is_finite() && v.is_finite() && a.is_finite() && dp.is_finite()) {
            return Gate::NonFinite;
        }
        // Gate on the regressor, not the target: truncating on |u| would bias the fit
        // (only the larger commands of a slow motion would survive).
        if v.abs() < self.min_speed {
            return Gate::DeadBand;
        }
        if u.abs() >= 99.5 {
            return Gate::Saturated;
        }
        let mut x = [0.0; MAX_FEATURES];
        for (xi, f) in x.iter_mut().zip(&self.features[..self.n_features]) {
            *xi = match f {
                Feature::Speed => v,
                Feature::Acceleration => a,
                Feature::DpSys => dp,
            };
        }
        if !self.rls.model().in_training_box(&x[..self.n_features]) {
            return Gate::OutsideBox;
        }
        if let Some(g) = self.guard.as_mut() {
            if g.offer(&x[..self.n_features], u) {
                return Gate::HeldOut;
            }
        }
        let r = self.rls.update(&x[..self.n_features], u);
        if r.rejected {
            Gate::NonFinite
        } else {
            Gate::Learned
        }
    }

    /// Continues from checkpointed weights (refused unless they belong to this partition);
    /// they were published before, so the guard counts them as good.
    pub fn restore(&mut self, w: &WeightsFile) -> Result<(), LmnError> {
        self.rls.restore(w)?;
        if let Some(g) = self.guard.as_mut() {
            g.set_good(self.rls.weights())?;
        }
        Ok(())
    }

    /// The weights to publish now, if any: without a guard the RLS weights; with one, what its
    /// verdict allows (the candidate, or the golden weights on a fallback).
    pub fn publishable(&mut self) -> Option<&[f64]> {
        match self.guard.as_mut() {
            None => Some(self.rls.weights()),
            Some(g) => match g.judge(&mut self.rls) {
                Verdict::Publish | Verdict::FallBack => Some(g.good_weights()),
                Verdict::Keep | Verdict::Wait => None,
            },
        }
    }

    /// The weights the controllers were last given (the guard's good weights, or the RLS
    /// weights without a guard).
    pub fn published_weights(&self) -> &[f64] {
        self.guard
            .as_ref()
            .map_or(self.rls.weights(), |g| g.good_weights())
    }

    /// The rollback guard, if enabled.
    pub fn guard(&self) -> Option<&RollbackGuard> {
        self.guard.as_ref()
    }

    /// The adapted weights (row-major `n_models × n_params`).
    pub fn weights(&self) -> &[f64] {
        self.rls.weights()
    }

    /// RLS updates so far.
    pub fn updates(&self) -> u64 {
        self.rls.updates()
    }

    /// Gate statistics.
    pub fn counts(&self) -> GateCounts {
        self.counts
    }

    /// The model (partition, fingerprint).
    pub fn model(&self) -> &Lmn {
        self.rls.model()
    }

    /// The RLS state (for checkpoints).
    pub fn rls(&self) -> &LocalRls {
        &self.rls
    }

    /// Cylinder index.
    pub fn cylinder(&self) -> usize {
        self.cylinder
    }

    /// Ticks between a command and the measurement that completes its sample (dead time +
    /// smoother lag).
    pub fn align_ticks(&self) -> u64 {
        self.align_ticks
    }

    /// Lag of the smoothed features behind the newest measurement [ticks].
    pub fn lag_ticks(&self) -> u64 {
        self.smoother.lag_ticks() as u64
    }
}
