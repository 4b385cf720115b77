//! Machine model of an 11 t class hydraulic excavator for learned cylinder-velocity control.
//!
//! Pure library, no IPC: machine descriptions and simulator parameters ([`machine`]), kinematics and IK ([`kinematics`]), TCP
//! trajectories ([`trajectory`]), the hydraulic plant with its sensor model ([`plant`],
//! [`hydraulics`], [`sensors`]), excitation signals with a workspace guard ([`excitation`]),
//! velocity / acceleration estimation ([`estimation`]) and evaluation metrics ([`metrics`]).
//!
//! Cylinders are indexed boom = 0, arm = 1, bucket = 2. Units are SI except joystick commands
//! (percent of full deflection, −100..100) and pressures (bar).
#![warn(missing_docs)]
// Per-cylinder state lives in parallel [_; 3] arrays; indexing them by cylinder reads clearer.
#![allow(clippy::needless_range_loop)]

pub mod kinematics;
pub mod machine;

pub use kinematics::{Kinematics, KinematicsError, Pose};
pub use machine::{
    CommandLimits, MachineDescription, MachineError, Mode, SimulatedMachine, SimulatorParams,
    Workspace, CYLINDERS,
};
pub mod dynamics;
pub mod hydraulics;
pub mod load;
pub mod plant;
pub mod sensors;

pub use dynamics::Oscillation;
pub use load::{ExternalLoad, LoadError, LoadSegment};
pub use plant::{CylinderModel, Plant, PlantParams, SectionFlow, Truth};
pub use sensors::Measurement;
pub mod estimation;
pub use estimation::{zero_phase_derivatives, CausalEstimator, LowPass};
pub mod features;
pub use features::{FeatureError, FeaturePipeline};
pub mod smoother;
pub use smoother::{FixedLagSmoother, Smoother, SmootherError};
pub mod trajectory;
pub use trajectory::{Phase, Reference, TaskConfig, Trajectory, TrajectoryError};
pub mod excitation;
pub mod metrics;
pub mod plausibility;
pub use excitation::{Excitation, ExcitationConfig, ExcitationError, WorkspaceGuard};
pub use plausibility::{Implausible, SensorRanges};
