//! The feature pipeline of a cylinder's inverse model: one description, stored in the model
//! file's metadata, read by training, the online learner, the controller and the evaluation.
//!
//! A sample pairs the features at tick k with the command of tick k − `delay_ticks`:
//!
//! | feature | training (`xcav train`) | learner | controller | evaluation |
//! | --- | --- | --- | --- | --- |
//! | `speed`, `acceleration` | local cubic smoother, ±`train_half_window`, centred | the same smoother, ±`half_window`, with that many ticks of lag (fixed-lag) | the planner's reference v_R, a_R at the preview horizon | smoother ±`half_window`, centred; on the simulator also the true values |
//! | `dp_sys` | the smoother's position kernel on Δp_sys, same window | the same, same window | first-order low-pass at `dp_sys_lowpass_hz` (causal) | as the learner, centred; also the true value |
//!
//! Samples where the smoothed speed is below `min_speed` are left out everywhere: standing
//! still, as inside the dead band, the command is ambiguous. The gate is on the feature, not on
//! the command, so it does not bias the fit.
//!
//! Why two windows: the golden-sample excitation is fast (steps every 0.2–2 s) and leveling is
//! slow (the boom at 5–27 mm/s). Measured against the simulator's true speed, the error of the
//! speed estimate is smallest at ±18 ticks on excitation data (2.6–3.2 mm/s RMS) and at ±40–50
//! ticks on leveling data (0.6–0.9 mm/s, against 1.9 mm/s with ±18). The learner is off the
//! critical path, so the lag of its wide window costs nothing.

use std::collections::BTreeMap;

use crate::smoother::{Smoother, SmootherError};

/// How one model's features are computed (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeaturePipeline {
    /// Dead time between a command and the features it is paired with [ticks].
    pub delay_ticks: usize,
    /// Samples with |smoothed speed| below this are left out [m/s].
    pub min_speed: f64,
    /// Smoother half-width for the golden-sample excitation data [ticks].
    pub train_half_window: usize,
    /// Smoother half-width for operation data (learner, evaluation) [ticks].
    pub half_window: usize,
    /// Cut-off of the controller's causal Δp_sys low-pass [Hz].
    pub dp_sys_lowpass_hz: f64,
}

/// A model file whose metadata does not describe a usable pipeline.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FeatureError {
    /// A key is missing.
    #[error("field `metadata.{0}` is missing (retrain the model with `xcav train`)")]
    Missing(&'static str),
    /// A key does not parse or is out of range.
    #[error("field `metadata.{key}`: `{value}` {reason}")]
    Invalid {
        /// The key.
        key: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: &'static str,
    },
    /// The smoother cannot be built.
    #[error("field `metadata.{key}`: {source}")]
    Smoother {
        /// The key.
        key: &'static str,
        /// Why.
        source: SmootherError,
    },
}

const DELAY: &str = "delay_ticks";
const MIN_SPEED: &str = "min_speed";
const TRAIN_WINDOW: &str = "train_smoother_half_window";
const WINDOW: &str = "smoother_half_window";
const DP_LOWPASS: &str = "dp_sys_lowpass_hz";

impl FeaturePipeline {
    /// Longest dead time a model file may declare [ticks]: 10 s at the 10 ms period, far
    /// beyond any hydraulic dead time, and small enough that dead time + smoother lag (the
    /// learner's alignment) cannot overflow.
    pub const MAX_DELAY_TICKS: usize = 1000;

    /// The pipeline `xcav train` writes for cylinder `cylinder` (0 boom, 1 arm, 2 bucket), with
    /// the dead time it found; windows as measured (module docs).
    pub fn for_training(cylinder: usize, delay_ticks: usize, min_speed: f64) -> Self {
        FeaturePipeline {
            delay_ticks,
            min_speed,
            train_half_window: 18,
            half_window: match cylinder {
                0 => 50,
                1 => 45,
                _ => 40,
            },
            dp_sys_lowpass_hz: 3.0,
        }
    }

    /// Reads the pipeline from a model's metadata; every key must be present and valid.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, FeatureError> {
        fn get<T: std::str::FromStr>(
            m: &BTreeMap<String, String>,
            key: &'static str,
        ) -> Result<T, FeatureError> {
            let v = m.get(key).ok_or(FeatureError::Missing(key))?;
            v.parse().map_err(|_| FeatureError::Invalid {
                key,
                value: v.clone(),
                reason: "does not parse",
            })
        }
        let p = FeaturePipeline {
            delay_ticks: get(m, DELAY)?,
            min_speed: get(m, MIN_SPEED)?,
            train_half_window: get(m, TRAIN_WINDOW)?,
            half_window: get(m, WINDOW)?,
            dp_sys_lowpass_hz: get(m, DP_LOWPASS)?,
        };
        let bad = |key, value: f64, reason| FeatureError::Invalid {
            key,
            value: value.to_string(),
            reason,
        };
        if p.delay_ticks > Self::MAX_DELAY_TICKS {
            return Err(FeatureError::Invalid {
                key: DELAY,
                value: p.delay_ticks.to_string(),
                reason: "exceeds FeaturePipeline::MAX_DELAY_TICKS (1000)",
            });
        }
        if !(p.min_speed.is_finite() && p.min_speed >= 0.0) {
            return Err(bad(MIN_SPEED, p.min_speed, "must be ≥ 0 and finite"));
        }
        if !(p.dp_sys_lowpass_hz.is_finite() && p.dp_sys_lowpass_hz > 0.0) {
            return Err(bad(
                DP_LOWPASS,
                p.dp_sys_lowpass_hz,
                "must be > 0 and finite",
            ));
        }
        for (key, w) in [(TRAIN_WINDOW, p.train_half_window), (WINDOW, p.half_window)] {
            Smoother::new(w, 0.01).map_err(|source| FeatureError::Smoother { key, source })?;
        }
        Ok(p)
    }

    /// Writes the pipeline into `model`'s metadata.
    pub fn stamp(&self, model: &mut lomonet::Lmn) {
        let mut m = BTreeMap::new();
        self.to_metadata(&mut m);
        for (k, v) in m {
            model.set_metadata(k, v);
        }
    }

    /// Writes the pipeline into a metadata map.
    pub fn to_metadata(&self, m: &mut BTreeMap<String, String>) {
        m.insert(DELAY.into(), self.delay_ticks.to_string());
        m.insert(MIN_SPEED.into(), self.min_speed.to_string());
        m.insert(TRAIN_WINDOW.into(), self.train_half_window.to_string());
        m.insert(WINDOW.into(), self.half_window.to_string());
        m.insert(DP_LOWPASS.into(), self.dp_sys_lowpass_hz.to_string());
    }

    /// The operation-data smoother at period `dt` [s].
    pub fn smoother(&self, dt: f64) -> Result<Smoother, SmootherError> {
        Smoother::new(self.half_window, dt)
    }

    /// The excitation-data smoother at period `dt` [s].
    pub fn train_smoother(&self, dt: f64) -> Result<Smoother, SmootherError> {
        Smoother::new(self.train_half_window, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_through_metadata() {
        let p = FeaturePipeline::for_training(0, 17, 0.004);
        let mut m = BTreeMap::new();
        p.to_metadata(&mut m);
        assert_eq!(FeaturePipeline::from_metadata(&m).unwrap(), p);
    }

    #[test]
    fn missing_or_bad_keys_are_named() {
        let mut m = BTreeMap::new();
        FeaturePipeline::for_training(1, 17, 0.004).to_metadata(&mut m);
        let mut no_delay = m.clone();
        no_delay.remove("delay_ticks");
        assert_eq!(
            FeaturePipeline::from_metadata(&no_delay).unwrap_err(),
            FeatureError::Missing("delay_ticks")
        );
        let mut bad = m.clone();
        bad.insert("dp_sys_lowpass_hz".into(), "-1".into());
        let e = FeaturePipeline::from_metadata(&bad)
            .unwrap_err()
            .to_string();
        assert!(e.contains("metadata.dp_sys_lowpass_hz"), "{e}");
        let mut wide = m.clone();
        wide.insert("smoother_half_window".into(), "1000".into());
        let e = FeaturePipeline::from_metadata(&wide)
            .unwrap_err()
            .to_string();
        assert!(e.contains("metadata.smoother_half_window"), "{e}");
    }

    /// Fuzz finding (`model_pipeline_metadata`): `delay_ticks = 18446744073709551615` was
    /// accepted, and the learner's dead time + smoother lag wrapped around to a small number.
    #[test]
    fn huge_delay_is_refused() {
        let mut m = BTreeMap::new();
        FeaturePipeline::for_training(0, 17, 0.004).to_metadata(&mut m);
        m.insert("delay_ticks".into(), usize::MAX.to_string());
        let e = FeaturePipeline::from_metadata(&m).unwrap_err().to_string();
        assert!(e.contains("metadata.delay_ticks"), "{e}");
        m.insert(
            "delay_ticks".into(),
            FeaturePipeline::MAX_DELAY_TICKS.to_string(),
        );
        assert!(FeaturePipeline::from_metadata(&m).is_ok());
    }
}
