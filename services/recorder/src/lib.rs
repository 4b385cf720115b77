//! `xcav recorder`: every topic of a stack into one MCAP file, and reading recordings back.
//!
//! Messages are stored as JSON with a JSON-Schema per channel (generated from the contract types),
//! so Foxglove can plot any field. Receiving runs on the main thread (one copy out of shared
//! memory, JSON encoding); compression and file I/O run on a writer thread so a slow disk never
//! stalls the receive loop. The file is written as `<out>.part`, locked, and renamed on a clean
//! finish, so a crash never leaves a truncated file under the final name; every complete chunk
//! is on disk within [`FLUSH_EVERY`], so a killed recorder's `.part` can be recovered
//! ([`recover`]), and a full disk still lets the file be finished (module `part`). Samples lost
//! to buffer overflow are counted per topic and stored as MCAP metadata (`xcav.drops`).

#![warn(missing_docs)]

mod part;
mod recording;
mod writer;

pub use part::{in_use, part_path, recording_path, recover, PartError, Recovered};
pub use recording::{Recording, RecordingError, Recovery, Truncation, TruncationReason};
pub use writer::{run, RecorderArgs, FLUSH_EVERY};

/// Every topic of the contract, in recording order.
pub fn topics() -> Vec<String> {
    let mut t = vec![
        shm_types::PLANT_STATE.to_string(),
        shm_types::PLANT_TRUTH.to_string(),
        shm_types::SETPOINT.to_string(),
    ];
    t.extend((0..shm_types::N_CYLINDERS).map(shm_types::command_service));
    t.extend((0..shm_types::N_CYLINDERS).map(shm_types::weights_service));
    t.extend([
        shm_types::TICK_DONE.to_string(),
        shm_types::STATUS.to_string(),
        shm_types::RUN_CONTROL.to_string(),
        shm_types::OPERATOR.to_string(),
    ]);
    t
}
