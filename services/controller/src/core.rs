//! The allocation-free controller tick.

use excavator::{FeatureError, FeaturePipeline, LowPass};
use lomonet::Lmn;
use shm_types::{
    Command, Header, PlantState, Setpoint, Weights, MAX_FEATURES, MAX_WEIGHT_PARAMS, PHASE_IDLE,
    TICK_NONE,
};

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
    dp_filter: LowPass,
    weights_version: u64,
    rejected_weights: u64,
}

impl CylinderController {
    /// Checks `model` against `cylinder` and the control period `period_s` and builds the
    /// controller; `kp` in % per m.
    pub fn new(
        cylinder: usize,
        model: Lmn,
        kp: f64,
        period_s: f64,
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
        Ok(Self {
            cylinder,
            n_features: names.len(),
            model,
            features,
            kp,
            dp_filter: LowPass::new(period_s, pipeline.dp_sys_lowpass_hz),
            weights_version: 0,
            rejected_weights: 0,
        })
    }

    /// Offers weights from the learner; applied only if they belong to this model's partition.
    /// Returns true when applied. Allocation free.
    pub fn offer_weights(&mut self, w: &Weights) -> bool {
        let ok = w.cylinder as usize == self.cylinder
            && w.fingerprint == self.model.fingerprint()
            && w.n_models as usize == self.model.n_models()
            && w.n_params as usize == self.model.n_params()
            && w.version > self.weights_version
            && self.model.set_weights(w.used()).is_ok();
        if ok {
            self.weights_version = w.version;
        } else {
            self.rejected_weights += 1;
        }
        ok
    }

    /// The command for the tick of `state`, given the newest setpoint (if any). Allocation free.
    pub fn step(&mut self, state: &PlantState, sp: Option<&Setpoint>) -> Command {
        let c = self.cylinder;
        // Filtered every tick, so the filter is settled when tracking starts; a non-finite
        // reading is skipped (the filter holds).
        let dp_sys = self.dp_filter.update(state.dp_sys);
        let mut x = [0.0; MAX_FEATURES];
        let (u_ff, u_fb) = match sp {
            Some(sp) if sp.phase != PHASE_IDLE => {
                for (xi, f) in x.iter_mut().zip(&self.features[..self.n_features]) {
                    *xi = match f {
                        Feature::Speed => sp.v_preview[c],
                        Feature::Acceleration => sp.a_preview[c],
                        Feature::DpSys => dp_sys,
                    };
                }
                let standing = sp.v_preview[c] == 0.0 && sp.a_preview[c] == 0.0 && sp.v[c] == 0.0;
                // Holding still needs no flow: do not let a model offset creep the cylinder.
                let ff = if standing {
                    0.0
                } else {
                    self.model.predict(&x[..self.n_features])
                };
                (ff, self.kp * (sp.s[c] - state.s[c]))
            }
            _ => (0.0, 0.0),
        };
        let raw = u_ff + u_fb;
        let u = if raw.is_finite() {
            raw.clamp(-100.0, 100.0)
        } else {
            0.0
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
            reserved: 0,
        }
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
