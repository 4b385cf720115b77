//! External loads on the simulated machine: soil resisting the tool while digging, a load the
//! cylinders cannot move (a stall against relief), a payload change. They are the "bad data" a
//! learner that stays on all the time must survive; a stack file schedules them as
//! `[[plant.load]]` segments.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The load acting at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExternalLoad {
    /// Force resisting each cylinder's motion [N] (≥ 0): it adds to the force the cylinder must
    /// push when extending and pull when retracting, like soil ahead of the bucket.
    pub resist_n: [f64; 3],
    /// Payload in the bucket [kg] instead of the unit's own; `None` keeps it.
    pub payload_kg: Option<f64>,
}

/// One scheduled load, as written in a stack file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadSegment {
    /// Plant time the load starts [s].
    pub start_s: f64,
    /// How long it acts [s]; omitted: until the end of the run (a lasting change).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// Force resisting the motion of boom, arm and bucket [kN] (≥ 0).
    pub resist_kn: [f64; 3],
    /// Payload in the bucket while the segment acts [kg]; omitted: the unit's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload_kg: Option<f64>,
}

/// A segment that cannot act as written.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("load[{index}].{field}: {reason}")]
pub struct LoadError {
    /// Position of the segment in the list.
    pub index: usize,
    /// The offending field.
    pub field: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl LoadSegment {
    /// Whether the segment acts at plant time `t` [s].
    pub fn active_at(&self, t: f64) -> bool {
        t >= self.start_s && self.duration_s.is_none_or(|d| t < self.start_s + d)
    }

    /// Whether the segment lasts to the end of the run.
    pub fn is_lasting(&self) -> bool {
        self.duration_s.is_none()
    }
}

/// Checks every segment: finite, non-negative times, forces and payloads.
pub fn validate(segments: &[LoadSegment]) -> Result<(), LoadError> {
    for (index, s) in segments.iter().enumerate() {
        let err = |field, reason| {
            Err(LoadError {
                index,
                field,
                reason,
            })
        };
        if !(s.start_s.is_finite() && s.start_s >= 0.0) {
            return err("start_s", "must be finite and ≥ 0");
        }
        if s.duration_s.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
            return err("duration_s", "must be finite and > 0");
        }
        if s.resist_kn.iter().any(|f| !(f.is_finite() && *f >= 0.0)) {
            return err("resist_kn", "must be finite and ≥ 0");
        }
        if s.payload_kg.is_some_and(|m| !(m.is_finite() && m >= 0.0)) {
            return err("payload_kg", "must be finite and ≥ 0");
        }
    }
    Ok(())
}

/// The load at plant time `t`: resisting forces of overlapping segments add up; the payload of
/// the last active segment that sets one wins.
pub fn load_at(segments: &[LoadSegment], t: f64) -> ExternalLoad {
    let mut load = ExternalLoad::default();
    for s in segments.iter().filter(|s| s.active_at(t)) {
        for (f, kn) in load.resist_n.iter_mut().zip(s.resist_kn) {
            *f += 1e3 * kn;
        }
        if s.payload_kg.is_some() {
            load.payload_kg = s.payload_kg;
        }
    }
    load
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(
        start_s: f64,
        duration_s: Option<f64>,
        resist: f64,
        payload: Option<f64>,
    ) -> LoadSegment {
        LoadSegment {
            start_s,
            duration_s,
            resist_kn: [0.0, resist, resist],
            payload_kg: payload,
        }
    }

    #[test]
    fn segments_act_in_their_window_and_add_up() {
        let s = [
            seg(10.0, Some(5.0), 20.0, None),
            seg(12.0, None, 5.0, Some(400.0)),
        ];
        assert_eq!(load_at(&s, 9.99), ExternalLoad::default());
        assert_eq!(load_at(&s, 10.0).resist_n, [0.0, 20e3, 20e3]);
        assert_eq!(load_at(&s, 13.0).resist_n, [0.0, 25e3, 25e3]);
        assert_eq!(load_at(&s, 13.0).payload_kg, Some(400.0));
        // The end is exclusive; a lasting segment never ends.
        assert_eq!(load_at(&s, 15.0).resist_n, [0.0, 5e3, 5e3]);
        assert_eq!(load_at(&s, 1e6).payload_kg, Some(400.0));
        assert!(s[1].is_lasting() && !s[0].is_lasting());
    }

    #[test]
    fn bad_segments_are_named() {
        let bad = [
            (seg(f64::NAN, None, 1.0, None), "start_s"),
            (seg(1.0, Some(0.0), 1.0, None), "duration_s"),
            (seg(1.0, None, -1.0, None), "resist_kn"),
            (seg(1.0, None, 1.0, Some(f64::INFINITY)), "payload_kg"),
        ];
        for (s, field) in bad {
            let e = validate(&[seg(0.0, None, 0.0, None), s]).unwrap_err();
            assert_eq!((e.index, e.field), (1, field), "{e}");
            assert!(e.to_string().starts_with(&format!("load[1].{field}")));
        }
        assert!(validate(&[seg(0.0, Some(1.0), 3.0, Some(0.0))]).is_ok());
    }
}
