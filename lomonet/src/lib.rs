//! # lomonet — local model networks (LoLiMoT) with allocation-free evaluation and local RLS
//!
//! * [`train`] builds a network `ŷ = Σ Φ_i(z)·x̃ᵀw_i` with the LoLiMoT algorithm from a
//!   [`Dataset`], with separate x (local model) and z (validity) inputs.
//! * [`Lmn::predict`] evaluates one sample without heap allocation (capacity
//!   [`MAX_MODELS`] local models, [`MAX_INPUTS`] inputs each for x and z).
//! * [`LocalRls`] adapts the local weights online on the frozen partition.
//! * Models are versioned JSON files ([`Lmn::save`], [`Lmn::load`]); weights travel on their
//!   own as [`WeightsFile`], checked against the partition [`Lmn::fingerprint`].
//!
//! Smoothness convention: `σ_ij = k_σ·Δ_ij` with `k_σ = smoothness/2.5` (LMN-Tool), see
//! [`TrainConfig`].
//!
//! ```
//! use lomonet::{train, Dataset, LocalRls, RlsConfig, TrainConfig};
//! let mut data = Dataset::new(vec!["u".into()], "y".into());
//! for k in 0..200 {
//!     let u = k as f64 / 199.0;
//!     data.push(&[u], 1.0 / (0.1 + u))?;
//! }
//! let cfg = TrainConfig {
//!     x_inputs: vec!["u".into()],
//!     z_inputs: vec!["u".into()],
//!     max_models: 10,
//!     ..Default::default()
//! };
//! let model = train(&data, None, &cfg, &mut |_| {})?;
//! assert_eq!(model.n_models(), 10);
//! assert!((model.predict(&[0.5]) - 1.0 / 0.6).abs() < 0.02);
//! let copy = lomonet::Lmn::from_json_str(&model.to_json_string()?)?;
//! assert_eq!(copy.fingerprint(), model.fingerprint());
//! let mut rls = LocalRls::new(&model, RlsConfig::default())?;
//! let step = rls.update(&[0.5], 2.0);
//! assert!(!step.rejected && step.models_updated > 0);
//! # Ok::<(), lomonet::LmnError>(())
//! ```
#![warn(missing_docs)]
// Small dense linear algebra reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

mod config;
mod dataset;
mod error;
mod fastexp;
mod file;
mod fingerprint;
pub mod join;
pub mod metrics;
mod model;
pub mod partition;
mod rls;
mod train;
pub mod wls;

pub use config::{LocalLoss, TrainConfig};
pub use dataset::Dataset;
pub use error::LmnError;
pub use file::{WeightsFile, MODEL_FORMAT_VERSION, WEIGHTS_FORMAT_VERSION};
pub use model::{HistoryEntry, InputLayout, Lmn, TrainSummary};
pub use partition::{Cut, Partition};
pub use rls::{LocalRls, RlsConfig, RlsUpdate};
pub use train::{train, TrainProgress};

/// Capacity of local linear models in one network.
pub const MAX_MODELS: usize = 128;
/// Capacity of x inputs and of z inputs (each).
pub const MAX_INPUTS: usize = 8;
