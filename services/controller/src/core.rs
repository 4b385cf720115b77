//! The allocation-free controller tick.

use crate::inverse::DeadBandGap;
use crate::pressure::DpSysInput;
use crate::time_warp::TimeWarp;
use excavator::{FeatureError, FeaturePipeline, Implausible, SensorRanges};
use lomonet::Lmn;
use shm_types::{
    Command, Header, PlantState, Setpoint, Weights, INPUT_SETPOINT_REFUSED, INPUT_STATE_HELD,
    INPUT_STATE_LOST, INPUT_TICK_BACKWARDS, INPUT_TICK_GAP, MAX_FEATURES, MAX_WEIGHT_PARAMS,
    PHASE_IDLE, TICK_NONE,
};

/// What the controller accepts as input: the machine's sensor ranges, and how long it holds the
/// last plausible state before it commands zero.
#[derive(Debug, Clone, Copy)]
pub struct InputLimits {
    /// The machine file's sensor ranges.
    pub ranges: SensorRanges,
    /// Ticks the last plausible state is held (the stack's `plant.stale_ticks`: as long as the
    /// plant itself holds a command).
    pub hold_ticks: u64,
}

/// Counts of implausible inputs since the start, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InputFaultCounts {
    /// States with an implausible reading this controller uses (its cylinder's length, Δp_sys).
    pub states: u64,
    /// Ticks commanded 0 because no plausible state was left within the hold time.
    pub lost: u64,
    /// Setpoints refused (non-finite or outside the strokes).
    pub setpoints: u64,
    /// States whose tick did not follow the last one.
    pub tick_backwards: u64,
    /// States after skipped ticks.
    pub tick_gaps: u64,
}

/// The last plausible reading: its tick and this cylinder's length.
#[derive(Debug, Clone, Copy)]
struct Plausible {
    tick: u64,
    s: f64,
}

/// Weights larger than this many times the model file's largest weight are refused.
pub const WEIGHT_LIMIT_FACTOR: f64 = 10.0;

/// How the controller closes its position loop and filters Δp_sys (the stack's
/// `[controller]` keys of the same names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopSettings {
    /// While the reference moves, the position error becomes a speed correction through the
    /// inverse model (false: the proportional gain in % per m throughout).
    pub speed_feedback: bool,
    /// Phase margin of the speed loop [deg]: its gain is (90° − margin) / the model's dead time.
    pub phase_margin_deg: f64,
    /// How fast the Δp_sys input follows a fall [Hz] ([`crate::pressure`]).
    pub dp_sys_fall_hz: f64,
    /// The Δp_sys input leads the pump's recovery by the model's dead time
    /// ([`crate::pressure`]).
    pub dp_sys_rise_ahead: bool,
    /// How fast the reference's time lag behind a lagging pump is given back [1/s]; `None`:
    /// the position loop follows the plan's own timing ([`crate::time_warp`]).
    pub time_warp_recovery_per_s: Option<f64>,
}

impl Default for LoopSettings {
    fn default() -> Self {
        LoopSettings {
            speed_feedback: true,
            phase_margin_deg: 45.0,
            dp_sys_fall_hz: 0.2,
            dp_sys_rise_ahead: false,
            time_warp_recovery_per_s: Some(1.0),
        }
    }
}

/// Gain [1/s] of the speed loop for a dead time of `delay_s`: the crossover at which an
/// integrator (a cylinder under speed control) behind that dead time keeps `phase_margin_deg`.
pub fn speed_loop_gain(delay_s: f64, phase_margin_deg: f64) -> f64 {
    (90.0 - phase_margin_deg).to_radians() / delay_s
}

/// Where a model feature comes from on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    /// `speed`: the reference cylinder velocity at the preview horizon [m/s].
    Speed,
    /// `acceleration`: the reference cylinder acceleration at the preview horizon [m/s²].
    Acceleration,
    /// `dp_sys`: the measured system pressure [bar], low-passed (the model's
    /// `metadata.dp_sys_lowpass_hz`): raw, its noise would jitter the command.
    DpSys,
}

impl Feature {
    /// Parses a model feature name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "speed" => Some(Self::Speed),
            "acceleration" => Some(Self::Acceleration),
            "dp_sys" => Some(Self::DpSys),
            _ => None,
        }
    }
}

/// A model file that cannot drive this controller.
#[derive(Debug, thiserror::Error)]
pub enum ModelCheckError {
    /// The model was trained for another cylinder.
    #[error("field `metadata.cylinder`: the model is for `{found}`, not `{expected}`")]
    WrongCylinder {
        /// The cylinder this controller drives.
        expected: String,
        /// The model's cylinder (or `none`).
        found: String,
    },
    /// A feature name the controller cannot supply.
    #[error("field `inputs`: unknown feature `{0}` (known: speed, acceleration, dp_sys)")]
    UnknownFeature(String),
    /// The model's feature pipeline is missing or invalid.
    #[error(transparent)]
    Pipeline(#[from] FeatureError),
    /// The model was trained at another control period.
    #[error("field `metadata.period_ms`: the model was trained at {model} ms, the stack runs at {stack} ms")]
    Period {
        /// The model's period (or `none`).
        model: String,
        /// The stack's period.
        stack: f64,
    },
    /// More inputs than the wire can carry.
    #[error("field `inputs`: {0} features, the wire carries at most {MAX_FEATURES} and {MAX_WEIGHT_PARAMS} parameters per local model")]
    TooManyFeatures(usize),
}

/// One cylinder's controller state.
pub struct CylinderController {
    cylinder: usize,
    model: Lmn,
    features: [Feature; MAX_FEATURES],
    n_features: usize,
    kp: f64,
    /// The speed loop's gain [1/s]; `None`: proportional feedback in % per m throughout.
    speed_gain: Option<f64>,
    /// The dead time of the model [s], the speed loop's design input.
    delay_s: f64,
    /// The inverse through the dead band's data-free gap.
    gap: Option<DeadBandGap>,
    /// The model's Δp_sys cut-off [Hz].
    dp_lowpass_hz: f64,
    dp_filter: DpSysInput,
    /// The reference's lag behind a lagging pump (`None`: the plan's own timing).
    time_warp: Option<TimeWarp>,
    /// Δp_sys as the inverse gets it, over plausible readings.
    dp_sys: f64,
    /// The position error of the last tick with a fresh state [m].
    last_error: f64,
    weights_version: u64,
    rejected_weights: u64,
    /// Largest |weight| of the model file, the scale of [`WEIGHT_LIMIT_FACTOR`].
    file_weight_max: f64,
    limits: InputLimits,
    period_s: f64,
    last_good: Option<Plausible>,
    last_tick: Option<u64>,
    faults: InputFaultCounts,
    first_fault: Option<Implausible>,
}

impl CylinderController {
    /// Checks `model` against `cylinder` and the control period `period_s` and builds the
    /// controller; `kp` in % per m.
    pub fn new(
        cylinder: usize,
        model: Lmn,
        kp: f64,
        period_s: f64,
        limits: InputLimits,
    ) -> Result<Self, ModelCheckError> {
        let expected = shm_types::cylinder_name(cylinder).to_string();
        let found = model
            .metadata()
            .get("cylinder")
            .cloned()
            .unwrap_or_else(|| "none".into());
        if found != expected {
            return Err(ModelCheckError::WrongCylinder { expected, found });
        }
        let period_ms = period_s * 1000.0;
        let model_period = model.metadata().get("period_ms");
        if model_period
            .and_then(|p| p.parse::<f64>().ok())
            .is_none_or(|p| (p - period_ms).abs() > 1e-9)
        {
            return Err(ModelCheckError::Period {
                model: model_period.cloned().unwrap_or_else(|| "none".into()),
                stack: period_ms,
            });
        }
        let pipeline = FeaturePipeline::from_metadata(model.metadata())?;
        let names = model.feature_names();
        if names.len() > MAX_FEATURES || model.n_params() > MAX_WEIGHT_PARAMS {
            return Err(ModelCheckError::TooManyFeatures(names.len()));
        }
        let mut features = [Feature::Speed; MAX_FEATURES];
        for (slot, name) in features.iter_mut().zip(names) {
            *slot = Feature::from_name(name)
                .ok_or_else(|| ModelCheckError::UnknownFeature(name.clone()))?;
        }
        let file_weight_max = model.weights().iter().fold(0.0f64, |m, w| m.max(w.abs()));
        let gap = DeadBandGap::of(&model, pipeline.min_speed);
        let delay_s = pipeline.delay_ticks.max(1) as f64 * period_s;
        let settings = LoopSettings::default();
        // `with_loop` derives the loop's gain and the Δp_sys filter from the settings.
        Ok(Self {
            speed_gain: None,
            delay_s,
            gap,
            dp_lowpass_hz: pipeline.dp_sys_lowpass_hz,
            cylinder,
            file_weight_max,
            n_features: names.len(),
            model,
            features,
            kp,
            dp_filter: DpSysInput::new(
                period_s,
                pipeline.dp_sys_lowpass_hz,
                settings.dp_sys_fall_hz,
                0.0,
            ),
            dp_sys: 0.0,
            time_warp: None,
            last_error: 0.0,
            weights_version: 0,
            rejected_weights: 0,
            limits,
            period_s,
            last_good: None,
            last_tick: None,
            faults: InputFaultCounts::default(),
            first_fault: None,
        }
        .with_loop(settings))
    }

    /// The same controller with `settings` for its position loop and Δp_sys input (`new` uses
    /// [`LoopSettings::default`]).
    pub fn with_loop(mut self, settings: LoopSettings) -> Self {
        self.speed_gain = (settings.speed_feedback && self.kp > 0.0)
            .then(|| speed_loop_gain(self.delay_s, settings.phase_margin_deg));
        let ahead_s = if settings.dp_sys_rise_ahead {
            self.delay_s
        } else {
            0.0
        };
        self.dp_filter = DpSysInput::new(
            self.period_s,
            self.dp_lowpass_hz,
            settings.dp_sys_fall_hz,
            ahead_s,
        );
        self.time_warp = settings
            .time_warp_recovery_per_s
            .map(|r| TimeWarp::new(self.period_s, r));
        self
    }

    /// The lag Δσ [s] the position loop follows the plan with (0 without the time warp).
    pub fn time_lag_s(&self) -> f64 {
        self.time_warp.as_ref().map_or(0.0, TimeWarp::lag_s)
    }

    /// The speed loop's gain [1/s], if the position error goes through the inverse.
    pub fn speed_gain(&self) -> Option<f64> {
        self.speed_gain
    }

    /// The inverse model at features `x`, bridged through the dead band's gap.
    pub fn inverse(&self, x: &[f64]) -> f64 {
        match &self.gap {
            Some(g) => g.command(&self.model, x),
            None => self.model.predict(x),
        }
    }

    /// [`inverse`](Self::inverse) at `x` and at `y`, which differ only in the speed: inside the
    /// dead band's gap the network's edges are read once for both
    /// ([`DeadBandGap::command_pair`]).
    fn inverse_pair(&self, x: &[f64], y: &[f64]) -> (f64, f64) {
        match &self.gap {
            Some(g) => g.command_pair(&self.model, x, y),
            None => (self.model.predict(x), self.model.predict(y)),
        }
    }

    /// Checks the readings of `state` this controller uses against the machine's sensor
    /// ranges, the last plausible reading and the tick sequence; returns the `INPUT_*` bits and
    /// this cylinder's length to use (`None`: nothing plausible within the hold time).
    fn check_state(&mut self, state: &PlantState) -> (u32, Option<f64>) {
        let c = self.cylinder;
        let k = state.header.tick;
        let mut bits = 0;
        match self.last_tick {
            Some(last) if k <= last => {
                // The plant restarted or the wire is confused: what was held belongs to
                // another sequence.
                bits |= INPUT_TICK_BACKWARDS;
                self.faults.tick_backwards += 1;
                self.last_good = None;
            }
            Some(last) if k > last.saturating_add(1) => {
                bits |= INPUT_TICK_GAP;
                self.faults.tick_gaps += 1;
            }
            _ => {}
        }
        self.last_tick = Some(k);
        let last = self
            .last_good
            .map(|g| (g.s, k.saturating_sub(g.tick) as f64 * self.period_s));
        let r = &self.limits.ranges;
        let check = r.check_length(c, state.s[c], last).and_then(|()| {
            if self.features[..self.n_features].contains(&Feature::DpSys) {
                r.check_pressure_difference("dp_sys", state.dp_sys)
            } else {
                Ok(())
            }
        });
        match check {
            Ok(()) => {
                self.last_good = Some(Plausible {
                    tick: k,
                    s: state.s[c],
                });
                // Filtered every tick, so the filter is settled when tracking starts.
                self.dp_sys = self.dp_filter.update(state.dp_sys);
                (bits, Some(state.s[c]))
            }
            Err(e) => {
                self.faults.states += 1;
                self.first_fault.get_or_insert(e);
                match self.last_good {
                    Some(g) if k.saturating_sub(g.tick) <= self.limits.hold_ticks => {
                        (bits | INPUT_STATE_HELD, Some(g.s))
                    }
                    _ => {
                        self.faults.lost += 1;
                        (bits | INPUT_STATE_HELD | INPUT_STATE_LOST, None)
                    }
                }
            }
        }
    }

    /// A setpoint is usable when this cylinder's references are finite and its length lies
    /// within the plausible range.
    fn setpoint_usable(&self, sp: &Setpoint) -> bool {
        let c = self.cylinder;
        let (lo, hi) = self.limits.ranges.length_m[c];
        [sp.v_preview[c], sp.a_preview[c], sp.v[c]]
            .iter()
            .all(|v| v.is_finite())
            && sp.s[c] >= lo
            && sp.s[c] <= hi
    }

    /// Offers weights from the learner; applied only if they belong to this model's partition,
    /// are finite, and none exceeds [`WEIGHT_LIMIT_FACTOR`] times the model file's largest
    /// (adaptation on a similar machine moves weights by tens of percent, not tenfold).
    /// Returns true when applied. Allocation free.
    pub fn offer_weights(&mut self, w: &Weights) -> bool {
        let limit = WEIGHT_LIMIT_FACTOR * self.file_weight_max;
        let ok = w.cylinder as usize == self.cylinder
            && w.fingerprint == self.model.fingerprint()
            && w.n_models as usize == self.model.n_models()
            && w.n_params as usize == self.model.n_params()
            && w.version > self.weights_version
            && w.used().iter().all(|v| v.is_finite() && v.abs() <= limit)
            && self.model.set_weights(w.used()).is_ok();
        if ok {
            self.weights_version = w.version;
        } else {
            self.rejected_weights += 1;
        }
        ok
    }

    /// The command for the tick of `state`, given the newest setpoint (if any). Allocation free.
    ///
    /// Implausible inputs never reach the model: an implausible state is replaced by the last
    /// plausible one for up to `hold_ticks`, then the command is 0; a setpoint that is not
    /// usable gives 0. The command's `input_faults` says which happened.
    pub fn step(&mut self, state: &PlantState, sp: Option<&Setpoint>) -> Command {
        let c = self.cylinder;
        let (mut input_faults, s_meas) = self.check_state(state);
        let dp_sys = self.dp_sys;
        let lag_s = match self.time_warp.as_mut() {
            Some(w) => {
                let plausible = self
                    .limits
                    .ranges
                    .check_pressure_difference("dp_sys", state.dp_sys)
                    .is_ok();
                w.update(plausible.then_some(state.dp_sys))
            }
            None => 0.0,
        };
        let sp = match sp {
            Some(sp) if !self.setpoint_usable(sp) => {
                input_faults |= INPUT_SETPOINT_REFUSED;
                self.faults.setpoints += 1;
                None
            }
            sp => sp,
        };
        let mut x = [0.0; MAX_FEATURES];
        let (u_ff, u_fb) = match (sp, s_meas) {
            (Some(sp), Some(s_meas)) if sp.phase != PHASE_IDLE => {
                for (xi, f) in x.iter_mut().zip(&self.features[..self.n_features]) {
                    *xi = match f {
                        Feature::Speed => sp.v_preview[c],
                        Feature::Acceleration => sp.a_preview[c],
                        Feature::DpSys => dp_sys,
                    };
                }
                let standing = sp.v_preview[c] == 0.0 && sp.a_preview[c] == 0.0 && sp.v[c] == 0.0;
                // A held state's position is stale: keep the correction the loop last had
                // instead of feeding back an error that only grows because nothing is measured.
                let e = if input_faults & INPUT_STATE_HELD != 0 {
                    self.last_error
                } else {
                    // The plan delayed by the pump's lag: s_R(t − Δσ) ≈ s_R − v_R·Δσ.
                    self.last_error = sp.s[c] - sp.v[c] * lag_s - s_meas;
                    self.last_error
                };
                let n = self.n_features;
                match self.speed_gain {
                    // Holding still needs no flow: do not let a model offset creep the
                    // cylinder; the proportional hold stays inside the dead band.
                    _ if standing => (0.0, self.kp * e),
                    Some(k) => {
                        let mut xc = x;
                        for (xi, f) in xc.iter_mut().zip(&self.features[..n]) {
                            if *f == Feature::Speed {
                                *xi += k * e;
                            }
                        }
                        let (ff, fc) = self.inverse_pair(&x[..n], &xc[..n]);
                        (ff, fc - ff)
                    }
                    None => (self.inverse(&x[..n]), self.kp * e),
                }
            }
            _ => (0.0, 0.0),
        };
        let raw = u_ff + u_fb;
        // Checked inputs keep this finite; should a model still produce a non-finite value,
        // nothing non-finite leaves the controller.
        let (u, u_ff, u_fb) = if raw.is_finite() {
            (raw.clamp(-100.0, 100.0), u_ff, u_fb)
        } else {
            (0.0, 0.0, 0.0)
        };
        Command {
            header: Header {
                tick: state.header.tick,
                t_origin_ns: state.header.t_origin_ns,
                ..Header::default()
            },
            u,
            u_ff,
            u_fb,
            features: x,
            n_features: self.n_features as u32,
            cylinder: c as u32,
            weights_version: self.weights_version,
            setpoint_tick: sp.map_or(TICK_NONE, |sp| sp.header.tick),
            saturated: u32::from(raw.abs() > 100.0 || !raw.is_finite()),
            input_faults,
            // The safety envelope is applied after the step (`service.rs`).
            ..Command::default()
        }
    }

    /// What it accepts as input.
    pub fn limits(&self) -> InputLimits {
        self.limits
    }

    /// Implausible inputs so far, by kind.
    pub fn input_faults(&self) -> InputFaultCounts {
        self.faults
    }

    /// The first implausible reading seen, naming its field.
    pub fn first_input_fault(&self) -> Option<Implausible> {
        self.first_fault
    }

    /// Version of the weights in use (0 = the model file's).
    pub fn weights_version(&self) -> u64 {
        self.weights_version
    }

    /// Weight messages refused so far (wrong fingerprint, size or version).
    pub fn rejected_weights(&self) -> u64 {
        self.rejected_weights
    }

    /// The model.
    pub fn model(&self) -> &Lmn {
        &self.model
    }
}
