//! Which sensor readings are physically possible on this machine: the ranges a machine file
//! declares (`[sensors]`: stroke ends plus a margin, the pressure transducers' range, the fastest
//! a cylinder can move). A reading outside them is a sensor or wire fault, never something a
//! model should be fed. Allocation free.

use crate::machine::MachineDescription;

/// Why a reading is not plausible. `field` is the wire field (`s[1]`, `dp_sys`, …).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Implausible {
    /// NaN or infinite.
    #[error("`{field}` is not finite ({value})")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// Outside the sensor's range.
    #[error("`{field}` = {value} is outside the sensor range [{lo}, {hi}]")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// Lowest plausible value.
        lo: f64,
        /// Highest plausible value.
        hi: f64,
    },
    /// Moved farther since the last plausible reading than the cylinder can.
    #[error("`{field}` jumped by {step} m, more than {max} m in that time")]
    Jump {
        /// The field.
        field: &'static str,
        /// The step [m].
        step: f64,
        /// The largest possible step [m].
        max: f64,
    },
}

/// The wire names of the cylinder lengths, for errors.
pub const LENGTH_FIELDS: [&str; 3] = ["s[0]", "s[1]", "s[2]"];

/// Plausible sensor ranges of one machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorRanges {
    /// Plausible cylinder lengths (stroke ends widened by `sensors.position_margin_m`) [m].
    pub length_m: [(f64, f64); 3],
    /// Plausible pressures (`sensors.pressure_range_bar`) [bar].
    pub pressure_bar: (f64, f64),
    /// Fastest possible cylinder speed (`sensors.max_speed_m_s`) [m/s].
    pub max_speed_m_s: f64,
}

impl SensorRanges {
    /// The ranges the machine file declares.
    pub fn of(machine: &MachineDescription) -> Self {
        let g = &machine.geometry;
        let s = &machine.sensors;
        let m = s.position_margin_m;
        let widen = |lo: f64, hi: f64| (lo - m, hi + m);
        SensorRanges {
            length_m: [
                widen(g.boom_cylinder.stroke_min_m, g.boom_cylinder.stroke_max_m),
                widen(g.arm_cylinder.stroke_min_m, g.arm_cylinder.stroke_max_m),
                widen(g.bucket_linkage.stroke_min_m, g.bucket_linkage.stroke_max_m),
            ],
            pressure_bar: (s.pressure_range_bar[0], s.pressure_range_bar[1]),
            max_speed_m_s: s.max_speed_m_s,
        }
    }

    /// Checks cylinder `i`'s length `s`; `last` is the last plausible length and how long ago
    /// it was read [s], for the jump test.
    pub fn check_length(
        &self,
        i: usize,
        s: f64,
        last: Option<(f64, f64)>,
    ) -> Result<(), Implausible> {
        let field = LENGTH_FIELDS[i];
        let (lo, hi) = self.length_m[i];
        in_range(field, s, lo, hi)?;
        if let Some((prev, dt)) = last {
            let max = self.max_speed_m_s * dt.max(0.0);
            let step = (s - prev).abs();
            if step > max {
                return Err(Implausible::Jump { field, step, max });
            }
        }
        Ok(())
    }

    /// Checks an absolute pressure reading.
    pub fn check_pressure(&self, field: &'static str, p: f64) -> Result<(), Implausible> {
        in_range(field, p, self.pressure_bar.0, self.pressure_bar.1)
    }

    /// Checks a difference of two pressure readings (Δp_sys).
    pub fn check_pressure_difference(
        &self,
        field: &'static str,
        dp: f64,
    ) -> Result<(), Implausible> {
        let span = self.pressure_bar.1 - self.pressure_bar.0;
        in_range(field, dp, -span, span)
    }
}

fn in_range(field: &'static str, value: f64, lo: f64, hi: f64) -> Result<(), Implausible> {
    if !value.is_finite() {
        Err(Implausible::NonFinite { field, value })
    } else if value < lo || value > hi {
        Err(Implausible::OutOfRange {
            field,
            value,
            lo,
            hi,
        })
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ranges() -> SensorRanges {
        SensorRanges::of(&MachineDescription::default_machine())
    }

    #[test]
    fn the_machine_files_ranges_are_its_strokes_widened_by_the_margin() {
        let m = MachineDescription::default_machine();
        let r = ranges();
        let margin = m.sensors.position_margin_m;
        assert!(margin > 0.0);
        assert_eq!(
            r.length_m[0].0,
            m.geometry.boom_cylinder.stroke_min_m - margin
        );
        assert_eq!(
            r.length_m[2].1,
            m.geometry.bucket_linkage.stroke_max_m + margin
        );
        assert_eq!(r.pressure_bar.1, m.sensors.pressure_range_bar[1]);
    }

    #[test]
    fn non_finite_out_of_range_and_jumping_readings_are_named() {
        let r = ranges();
        let (lo, hi) = r.length_m[1];
        let mid = 0.5 * (lo + hi);
        assert_eq!(r.check_length(1, mid, None), Ok(()));
        assert!(matches!(
            r.check_length(1, f64::NAN, None),
            Err(Implausible::NonFinite { field: "s[1]", .. })
        ));
        assert!(matches!(
            r.check_length(1, hi + 1e-6, None),
            Err(Implausible::OutOfRange { field: "s[1]", .. })
        ));
        // 10 ms at the fastest speed is the largest step; just above it is a jump.
        let max = r.max_speed_m_s * 0.01;
        assert_eq!(
            r.check_length(1, mid + 0.99 * max, Some((mid, 0.01))),
            Ok(())
        );
        assert!(matches!(
            r.check_length(1, mid + 1.01 * max, Some((mid, 0.01))),
            Err(Implausible::Jump { field: "s[1]", .. })
        ));
        assert!(r.check_pressure("p_pump", 1e12).is_err());
        assert!(r.check_pressure("p_pump", f64::INFINITY).is_err());
        assert_eq!(r.check_pressure("p_pump", 250.0), Ok(()));
        assert_eq!(r.check_pressure_difference("dp_sys", -30.0), Ok(()));
        let e = r.check_pressure("p_ls", 1e12).unwrap_err().to_string();
        assert!(e.contains("`p_ls`") && e.contains("sensor range"), "{e}");
    }
}
