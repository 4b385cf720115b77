//! Shared by the speed measurements.
pub mod drive;
