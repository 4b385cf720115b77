//! TCP tasks (leveling, sloping) turned into cylinder-space references s_R, v_R, a_R.
//!
//! A plan is: an approach from the current cylinder lengths (quintic in cylinder space), a pause,
//! then back-and-forth straight-line strokes with smooth speed profiles (acceleration ramps are
//! smoothsteps, so the acceleration is continuous), separated by pauses. Planning checks every
//! point against the strokes; sampling is closed form (analytic IK) and never allocates.

use crate::kinematics::{Kinematics, KinematicsError, Pose};
use serde::{Deserialize, Serialize};
use thiserror::Error;

fn default_approach_speed() -> f64 {
    0.08
}
fn default_approach_accel() -> f64 {
    0.2
}
fn default_calibration() -> f64 {
    0.10
}

/// Longest calibration excursion a task may ask for [m of cylinder stroke].
pub const MAX_CALIBRATION_M: f64 = 0.3;
/// The calibration excursion keeps this far from each stroke end [m].
pub const CALIBRATION_END_MARGIN_M: f64 = 0.05;

/// Most one-way strokes a task may ask for: a plan holds two segments per stroke, so an
/// unbounded count from a stack file would be an unbounded allocation.
pub const MAX_STROKES: usize = 10_000;
/// Longest pause between strokes [s].
pub const MAX_PAUSE_S: f64 = 3600.0;
/// Longest plan [s] (approach, strokes and pauses): a day. A task far slower than any
/// excavator's (a `speed` of 1e-9 m/s, or [`MAX_STROKES`] × [`MAX_PAUSE_S`]) is refused with
/// the key to change instead of planning for ages.
pub const MAX_PLAN_S: f64 = 86_400.0;
/// Most samples per moving segment when [`Trajectory::plan`] looks for the peak cylinder
/// speeds: every 10 ms up to 200 s, coarser beyond (so planning costs the same however long
/// the plan is).
const PEAK_SAMPLES_PER_SEGMENT: usize = 20_000;

/// A TCP task, as written in a stack file (`kind = "leveling"` or `kind = "sloping"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum TaskConfig {
    /// Horizontal line at height `z` with a fixed bucket angle.
    Leveling {
        /// Height of the line [m] (boom-foot frame).
        z: f64,
        /// Reach where the first stroke starts [m].
        x_start: f64,
        /// Reach where the first stroke ends [m].
        x_end: f64,
        /// Cruise TCP speed [m/s].
        speed: f64,
        /// Peak TCP acceleration [m/s²].
        accel: f64,
        /// Absolute bucket angle φ [rad].
        bucket_angle: f64,
        /// Number of one-way strokes (odd ones start → end, even ones back).
        strokes: usize,
        /// Pause before, between and after strokes [s].
        pause: f64,
        /// Peak cylinder speed of the approach [m/s].
        #[serde(default = "default_approach_speed")]
        approach_speed: f64,
        /// Peak cylinder acceleration of the approach [m/s²].
        #[serde(default = "default_approach_accel")]
        approach_accel: f64,
        /// Calibration excursion before the approach [m of stroke per cylinder; 0 = none]: each
        /// cylinder first moves this far *away* from the start pose, then approaches it, so the
        /// learner has seen both directions of every cylinder before the first stroke.
        #[serde(default = "default_calibration")]
        calibration_m: f64,
    },
    /// Straight line rising `slope_percent` per 100 m of reach (z = z_start + slope·(x − x_start)).
    Sloping {
        /// Height at `x_start` [m].
        z_start: f64,
        /// Reach where the first stroke starts [m].
        x_start: f64,
        /// Reach where the first stroke ends [m].
        x_end: f64,
        /// Slope dz/dx in percent.
        slope_percent: f64,
        /// Cruise TCP speed [m/s].
        speed: f64,
        /// Peak TCP acceleration [m/s²].
        accel: f64,
        /// Absolute bucket angle φ [rad].
        bucket_angle: f64,
        /// Number of one-way strokes.
        strokes: usize,
        /// Pause before, between and after strokes [s].
        pause: f64,
        /// Peak cylinder speed of the approach [m/s].
        #[serde(default = "default_approach_speed")]
        approach_speed: f64,
        /// Peak cylinder acceleration of the approach [m/s²].
        #[serde(default = "default_approach_accel")]
        approach_accel: f64,
        /// Calibration excursion before the approach [m of stroke per cylinder; 0 = none]: each
        /// cylinder first moves this far *away* from the start pose, then approaches it, so the
        /// learner has seen both directions of every cylinder before the first stroke.
        #[serde(default = "default_calibration")]
        calibration_m: f64,
    },
}

impl TaskConfig {
    /// The default leveling task: z = −1.6 m, x 6.7 → 4.0 m at 0.3 m/s, bucket at −45°.
    pub fn default_leveling() -> Self {
        TaskConfig::Leveling {
            z: -1.6,
            x_start: 6.7,
            x_end: 4.0,
            speed: 0.3,
            accel: 0.3,
            bucket_angle: -std::f64::consts::FRAC_PI_4,
            strokes: 4,
            pause: 1.0,
            approach_speed: default_approach_speed(),
            approach_accel: default_approach_accel(),
            calibration_m: default_calibration(),
        }
    }

    /// A 20 % slope over the same reach.
    pub fn default_sloping() -> Self {
        TaskConfig::Sloping {
            z_start: -1.6,
            x_start: 6.7,
            x_end: 4.0,
            slope_percent: 20.0,
            speed: 0.3,
            accel: 0.3,
            bucket_angle: -std::f64::consts::FRAC_PI_4,
            strokes: 4,
            pause: 1.0,
            approach_speed: default_approach_speed(),
            approach_accel: default_approach_accel(),
            calibration_m: default_calibration(),
        }
    }

    /// Line end points, speed, accel, strokes, pause, approach limits.
    fn parts(&self) -> (Pose, Pose, f64, f64, usize, f64, f64, f64) {
        match *self {
            TaskConfig::Leveling {
                z,
                x_start,
                x_end,
                speed,
                accel,
                bucket_angle,
                strokes,
                pause,
                approach_speed,
                approach_accel,
                ..
            } => (
                Pose::new(x_start, z, bucket_angle),
                Pose::new(x_end, z, bucket_angle),
                speed,
                accel,
                strokes,
                pause,
                approach_speed,
                approach_accel,
            ),
            TaskConfig::Sloping {
                z_start,
                x_start,
                x_end,
                slope_percent,
                speed,
                accel,
                bucket_angle,
                strokes,
                pause,
                approach_speed,
                approach_accel,
                ..
            } => (
                Pose::new(x_start, z_start, bucket_angle),
                Pose::new(
                    x_end,
                    z_start + slope_percent / 100.0 * (x_end - x_start),
                    bucket_angle,
                ),
                speed,
                accel,
                strokes,
                pause,
                approach_speed,
                approach_accel,
            ),
        }
    }

    /// The calibration excursion [m].
    pub fn calibration_m(&self) -> f64 {
        match *self {
            TaskConfig::Leveling { calibration_m, .. }
            | TaskConfig::Sloping { calibration_m, .. } => calibration_m,
        }
    }

    /// Checks the task's own values (finite, in range, a stroke of at least 1 mm); whether the
    /// path is reachable needs the machine ([`Trajectory::plan`]).
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        let (pa, pb, speed, accel, strokes, pause, app_v, app_a) = self.parts();
        // The keys of the file: a sloping line's end height comes from its slope.
        let z = match self {
            TaskConfig::Leveling { .. } => "z",
            TaskConfig::Sloping { .. } => "z_start",
        };
        for (k, v) in [
            ("x_start", pa.x),
            ("x_end", pb.x),
            (z, pa.z),
            ("slope_percent", pb.z),
            ("bucket_angle", pa.phi),
        ] {
            if !v.is_finite() {
                return Err(TrajectoryError::Invalid {
                    key: k,
                    reason: format!("must be finite, got {v}"),
                });
            }
        }
        finite_pos("speed", speed)?;
        finite_pos("accel", accel)?;
        finite_pos("approach_speed", app_v)?;
        finite_pos("approach_accel", app_a)?;
        let cal = self.calibration_m();
        if !(0.0..=MAX_CALIBRATION_M).contains(&cal) {
            return Err(TrajectoryError::Invalid {
                key: "calibration_m",
                reason: format!("must be in 0..={MAX_CALIBRATION_M} m, got {cal}"),
            });
        }
        if !(1..=MAX_STROKES).contains(&strokes) {
            return Err(TrajectoryError::Invalid {
                key: "strokes",
                reason: format!("must be in 1..={MAX_STROKES}, got {strokes}"),
            });
        }
        if !(pause.is_finite() && (0.0..=MAX_PAUSE_S).contains(&pause)) {
            return Err(TrajectoryError::Invalid {
                key: "pause",
                reason: format!("must be a finite number in [0, {MAX_PAUSE_S}] s, got {pause}"),
            });
        }
        let dx = pb.x - pa.x;
        let dz = pb.z - pa.z;
        let d = (dx * dx + dz * dz).sqrt();
        if d < 1e-3 {
            return Err(TrajectoryError::Invalid {
                key: "x_end",
                reason: "stroke shorter than 1 mm".into(),
            });
        }
        let profile = Profile::new(d, speed, accel);
        if !(0.0..=MAX_PLAN_S).contains(&profile.total) {
            // Too slow to cruise, or too slow to reach cruise speed within the stroke.
            let key = if profile.v < speed { "accel" } else { "speed" };
            return Err(TrajectoryError::Invalid {
                key,
                reason: format!(
                    "one stroke of {d:.3} m at {speed} m/s, {accel} m/s² lasts {:.3e} s, \
                     more than a whole plan may ({MAX_PLAN_S} s)",
                    profile.total
                ),
            });
        }
        let total = strokes as f64 * (profile.total + pause) + pause;
        if !(0.0..=MAX_PLAN_S).contains(&total) {
            return Err(TrajectoryError::Invalid {
                key: "strokes",
                reason: format!(
                    "{strokes} strokes of {:.3} s with {pause} s pauses last {total:.0} s, \
                     more than a plan may ({MAX_PLAN_S} s)",
                    profile.total
                ),
            });
        }
        Ok(())
    }

    /// Height of the design surface at reach `x` (the line extended).
    pub fn surface_z(&self, x: f64) -> f64 {
        match *self {
            TaskConfig::Leveling { z, .. } => z,
            TaskConfig::Sloping {
                z_start,
                x_start,
                slope_percent,
                ..
            } => z_start + slope_percent / 100.0 * (x - x_start),
        }
    }
}

/// Planning failures.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// A task parameter is out of range.
    #[error("task: invalid `{key}`: {reason}")]
    Invalid {
        /// Field name.
        key: &'static str,
        /// Why.
        reason: String,
    },
    /// A point of the path is outside the workspace.
    #[error("task path not reachable at x = {x:.3} m, z = {z:.3} m: {source}")]
    Unreachable {
        /// Reach [m].
        x: f64,
        /// Height [m].
        z: f64,
        /// Kinematic reason.
        source: KinematicsError,
    },
    /// The start lengths are invalid.
    #[error("start lengths invalid: {0}")]
    Start(KinematicsError),
    /// A cylinder would have to move faster than allowed.
    #[error("{cylinder} cylinder needs {needed:.3} m/s, limit {limit:.3} m/s")]
    SpeedLimit {
        /// Cylinder name.
        cylinder: &'static str,
        /// Peak speed of the plan [m/s].
        needed: f64,
        /// Allowed [m/s].
        limit: f64,
    },
}

/// Phase of the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Moving from the start pose to the first stroke.
    #[default]
    Approach,
    /// On the design line — metrics are computed over this phase.
    Tracking,
    /// Holding between strokes.
    Pause,
    /// The plan is finished; holding the end.
    Done,
}

impl Phase {
    /// Stable numeric code for wire formats (0..=3).
    pub fn code(self) -> u8 {
        match self {
            Phase::Approach => 0,
            Phase::Tracking => 1,
            Phase::Pause => 2,
            Phase::Done => 3,
        }
    }
    /// Inverse of [`Phase::code`].
    pub fn from_code(c: u8) -> Option<Phase> {
        match c {
            0 => Some(Phase::Approach),
            1 => Some(Phase::Tracking),
            2 => Some(Phase::Pause),
            3 => Some(Phase::Done),
            _ => None,
        }
    }
}

/// Reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Reference {
    /// Cylinder lengths [m].
    pub s: [f64; 3],
    /// Cylinder velocities [m/s].
    pub v: [f64; 3],
    /// Cylinder accelerations [m/s²].
    pub a: [f64; 3],
    /// TCP pose.
    pub tcp: Pose,
    /// Phase.
    pub phase: Phase,
}

/// Smooth rest-to-rest speed profile over distance `d`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Profile {
    d: f64,
    v: f64,
    ta: f64,
    total: f64,
}

impl Profile {
    fn new(d: f64, speed: f64, accel: f64) -> Self {
        // Smoothstep ramp: peak acceleration 1.5·V/T_a.
        let mut v = speed;
        let mut ta = 1.5 * v / accel;
        if d < v * ta {
            v = (d * accel / 1.5).sqrt();
            ta = 1.5 * v / accel;
        }
        let tc = (d - v * ta) / v;
        Profile {
            d,
            v,
            ta,
            total: 2.0 * ta + tc.max(0.0),
        }
    }

    fn ramp(&self, t: f64) -> (f64, f64, f64) {
        let tau = (t / self.ta).clamp(0.0, 1.0);
        let p = self.v * self.ta * (tau.powi(3) - 0.5 * tau.powi(4));
        let v = self.v * (3.0 * tau * tau - 2.0 * tau.powi(3));
        let a = self.v / self.ta * (6.0 * tau - 6.0 * tau * tau);
        (p, v, a)
    }

    /// (distance, speed, acceleration) along the path at time `t` into the stroke.
    fn eval(&self, t: f64) -> (f64, f64, f64) {
        let t = t.clamp(0.0, self.total);
        if t <= self.ta {
            self.ramp(t)
        } else if t >= self.total - self.ta {
            let (p, v, a) = self.ramp(self.total - t);
            (self.d - p, v, -a)
        } else {
            (0.5 * self.v * self.ta + self.v * (t - self.ta), self.v, 0.0)
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Kind {
    /// Quintic rest-to-rest in cylinder space.
    Approach { s0: [f64; 3], s1: [f64; 3] },
    /// Hold cylinder lengths.
    Hold { s: [f64; 3] },
    /// Straight TCP line.
    Line {
        p0: Pose,
        dir: [f64; 2],
        profile: Profile,
    },
}

#[derive(Debug, Clone, PartialEq)]
struct Segment {
    t0: f64,
    t1: f64,
    kind: Kind,
    phase: Phase,
}

/// A planned reference.
#[derive(Debug, Clone)]
pub struct Trajectory {
    kin: Kinematics,
    segments: Vec<Segment>,
    duration: f64,
    peak_speed: [f64; 3],
}

fn finite_pos(key: &'static str, v: f64) -> Result<(), TrajectoryError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(TrajectoryError::Invalid {
            key,
            reason: format!("must be a finite number > 0, got {v}"),
        })
    }
}

impl Trajectory {
    /// Plan `task` starting from cylinder lengths `start` (the current plant state).
    pub fn plan(
        task: &TaskConfig,
        kin: &Kinematics,
        start: [f64; 3],
    ) -> Result<Trajectory, TrajectoryError> {
        task.validate()?;
        let (pa, pb, speed, accel, strokes, pause, app_v, app_a) = task.parts();
        let dx = pb.x - pa.x;
        let dz = pb.z - pa.z;
        let d = (dx * dx + dz * dz).sqrt();
        kin.check_strokes(start).map_err(TrajectoryError::Start)?;

        // Every centimetre of the line must be inside the strokes.
        let n = (d / 0.01).ceil() as usize;
        for k in 0..=n {
            let f = k as f64 / n as f64;
            let p = Pose::new(pa.x + f * dx, pa.z + f * dz, pa.phi);
            kin.inverse(p)
                .map_err(|source| TrajectoryError::Unreachable {
                    x: p.x,
                    z: p.z,
                    source,
                })?;
        }
        let s_a = kin
            .inverse(pa)
            .map_err(|source| TrajectoryError::Unreachable {
                x: pa.x,
                z: pa.z,
                source,
            })?;
        let s_b = kin
            .inverse(pb)
            .map_err(|source| TrajectoryError::Unreachable {
                x: pb.x,
                z: pb.z,
                source,
            })?;

        // Quintic: peak speed 1.875·Δ/T, peak acceleration 5.7735·Δ/T².
        let (mut t_speed, mut t_accel) = (0.0f64, 0.0f64);
        for i in 0..3 {
            let ds = (s_a[i] - start[i]).abs();
            t_speed = t_speed.max(1.875 * ds / app_v);
            t_accel = t_accel.max((5.7735 * ds / app_a).sqrt());
        }
        let t_direct = t_speed.max(t_accel).max(1.0);
        let strokes_s = strokes as f64 * (Profile::new(d, speed, accel).total + pause) + pause;
        if !(0.0..=MAX_PLAN_S).contains(&(t_direct + strokes_s)) {
            let key = if t_accel > t_speed {
                "approach_accel"
            } else {
                "approach_speed"
            };
            return Err(TrajectoryError::Invalid {
                key,
                reason: format!(
                    "the approach from the start lengths lasts {t_direct:.3e} s and the strokes \
                     {strokes_s:.0} s, more than a plan may ({MAX_PLAN_S} s)"
                ),
            });
        }
        let quintic_time = |from: [f64; 3], to: [f64; 3]| {
            let mut t_app: f64 = 1.0;
            for i in 0..3 {
                let ds = (to[i] - from[i]).abs();
                t_app = t_app
                    .max(1.875 * ds / app_v)
                    .max((5.7735 * ds / app_a).sqrt());
            }
            t_app
        };
        let mut segs = Vec::with_capacity(2 * strokes + 3);
        let mut t = 0.0;
        // The approach: through the calibration excursion's turning point, if any, to s_a.
        let cal = task.calibration_m();
        let turn = (cal > 0.0).then(|| calibration_pose(kin, start, s_a, cal));
        let mut from = start;
        for to in turn.into_iter().chain([s_a]) {
            let dt = quintic_time(from, to);
            segs.push(Segment {
                t0: t,
                t1: t + dt,
                kind: Kind::Approach { s0: from, s1: to },
                phase: Phase::Approach,
            });
            t += dt;
            from = to;
        }
        segs.push(Segment {
            t0: t,
            t1: t + pause,
            kind: Kind::Hold { s: s_a },
            phase: Phase::Pause,
        });
        t += pause;
        let profile = Profile::new(d, speed, accel);
        for k in 0..strokes {
            let forward = k % 2 == 0;
            let (p0, dir, s_end) = if forward {
                (pa, [dx / d, dz / d], s_b)
            } else {
                (pb, [-dx / d, -dz / d], s_a)
            };
            segs.push(Segment {
                t0: t,
                t1: t + profile.total,
                kind: Kind::Line { p0, dir, profile },
                phase: Phase::Tracking,
            });
            t += profile.total;
            segs.push(Segment {
                t0: t,
                t1: t + pause,
                kind: Kind::Hold { s: s_end },
                phase: Phase::Pause,
            });
            t += pause;
        }
        let mut traj = Trajectory {
            kin: kin.clone(),
            segments: segs,
            duration: t,
            peak_speed: [0.0; 3],
        };
        (traj.peak_speed, _) = traj.find_peak_speeds();
        Ok(traj)
    }

    /// Peak |v| per cylinder, and the number of samples that took: holds do not move, and every
    /// forward (backward) stroke is the same line with the same profile, so the approach and
    /// the first stroke each way are sampled, every 10 ms, at most
    /// [`PEAK_SAMPLES_PER_SEGMENT`] times each. The cost does not grow with the plan.
    fn find_peak_speeds(&self) -> ([f64; 3], usize) {
        let mut peak = [0.0f64; 3];
        let mut samples = 0;
        let moving = self
            .segments
            .iter()
            .filter(|s| !matches!(s.kind, Kind::Hold { .. }));
        let mut seen_lines: Vec<&Kind> = Vec::with_capacity(2);
        for seg in moving {
            if matches!(seg.kind, Kind::Line { .. }) {
                if seen_lines.contains(&&seg.kind) {
                    continue;
                }
                seen_lines.push(&seg.kind);
            }
            let len = seg.t1 - seg.t0;
            // t1 − t0 of a late segment carries the rounding of its large times: without the
            // slack, a stroke late in a long plan could get one sample more than the same
            // stroke early in it.
            let n = ((len / 0.01 - 1e-6).ceil() as usize).clamp(1, PEAK_SAMPLES_PER_SEGMENT);
            for k in 0..=n {
                let r = self.sample(seg.t0 + len * k as f64 / n as f64);
                for i in 0..3 {
                    peak[i] = peak[i].max(r.v[i].abs());
                }
            }
            samples += n + 1;
        }
        (peak, samples)
    }

    /// Plan and refuse plans whose cylinder speeds exceed `limits` [m/s].
    pub fn plan_with_limits(
        task: &TaskConfig,
        kin: &Kinematics,
        start: [f64; 3],
        limits: [f64; 3],
    ) -> Result<Trajectory, TrajectoryError> {
        let t = Self::plan(task, kin, start)?;
        for i in 0..3 {
            if t.peak_speed[i] > limits[i] {
                return Err(TrajectoryError::SpeedLimit {
                    cylinder: crate::machine::CYLINDERS[i],
                    needed: t.peak_speed[i],
                    limit: limits[i],
                });
            }
        }
        Ok(t)
    }

    /// Total duration [s].
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Peak |v| per cylinder over the plan [m/s].
    pub fn peak_speeds(&self) -> [f64; 3] {
        self.peak_speed
    }

    /// (start, end) times of every tracking stroke.
    pub fn tracking_windows(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.segments
            .iter()
            .filter(|s| s.phase == Phase::Tracking)
            .map(|s| (s.t0, s.t1))
    }

    /// Reference `preview` seconds ahead of `t` (feed-forward leads the plant's dead time).
    pub fn sample_preview(&self, t: f64, preview: f64) -> Reference {
        self.sample(t + preview)
    }

    fn line_state(
        &self,
        p0: &Pose,
        dir: &[f64; 2],
        profile: &Profile,
        tau: f64,
    ) -> (Pose, [f64; 3], [f64; 3]) {
        let (d, v, _) = profile.eval(tau);
        let pose = Pose::new(p0.x + d * dir[0], p0.z + d * dir[1], p0.phi);
        let th = self.kin.inverse_joints(pose).unwrap_or([0.0; 3]);
        let s = self.kin.cylinder_lengths_unchecked(th);
        let rate = [v * dir[0], v * dir[1], 0.0];
        let vel = match (
            self.kin.joint_velocity(th, rate),
            self.kin.cylinder_rates(th),
        ) {
            (Ok(td), Ok(dd)) => [dd[0] * td[0], dd[1] * td[1], dd[2] * td[2]],
            _ => [0.0; 3],
        };
        (pose, s, vel)
    }

    /// Reference at time `t` since the start (holds the end after [`Self::duration`]).
    pub fn sample(&self, t: f64) -> Reference {
        let t = if t.is_finite() { t.max(0.0) } else { 0.0 };
        let idx = self.segments.partition_point(|s| s.t1 < t);
        let Some(seg) = self.segments.get(idx) else {
            let mut r = self.sample(self.duration);
            r.phase = Phase::Done;
            r.v = [0.0; 3];
            r.a = [0.0; 3];
            return r;
        };
        let tau = t - seg.t0;
        match &seg.kind {
            Kind::Approach { s0, s1 } => {
                let dur = seg.t1 - seg.t0;
                let x = (tau / dur).clamp(0.0, 1.0);
                let f = x * x * x * (10.0 - 15.0 * x + 6.0 * x * x);
                let fd = 30.0 * x * x * (1.0 - x) * (1.0 - x) / dur;
                let fdd = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (dur * dur);
                let mut r = Reference {
                    phase: seg.phase,
                    ..Default::default()
                };
                for i in 0..3 {
                    let ds = s1[i] - s0[i];
                    r.s[i] = s0[i] + ds * f;
                    r.v[i] = ds * fd;
                    r.a[i] = ds * fdd;
                }
                r.tcp = self.kin.forward_clamped(r.s);
                r
            }
            Kind::Hold { s } => Reference {
                s: *s,
                v: [0.0; 3],
                a: [0.0; 3],
                tcp: self.kin.forward_clamped(*s),
                phase: seg.phase,
            },
            Kind::Line { p0, dir, profile } => {
                let (pose, s, v) = self.line_state(p0, dir, profile, tau);
                // a = d/dt(D·J⁻¹·ẏ): central difference of the closed-form velocity.
                let h = 1e-4;
                let (lo, hi) = ((tau - h).max(0.0), (tau + h).min(profile.total));
                let (_, _, v_lo) = self.line_state(p0, dir, profile, lo);
                let (_, _, v_hi) = self.line_state(p0, dir, profile, hi);
                let mut a = [0.0; 3];
                if hi > lo {
                    for i in 0..3 {
                        a[i] = (v_hi[i] - v_lo[i]) / (hi - lo);
                    }
                }
                Reference {
                    s,
                    v,
                    a,
                    tcp: pose,
                    phase: seg.phase,
                }
            }
        }
    }
}

/// Where the calibration excursion of `cal` metres turns back, per cylinder: away from the
/// approach's direction (from `start` toward `target`), or toward it where the stroke ends
/// leave no room, always [`CALIBRATION_END_MARGIN_M`] inside the strokes.
pub fn calibration_pose(kin: &Kinematics, start: [f64; 3], target: [f64; 3], cal: f64) -> [f64; 3] {
    std::array::from_fn(|i| {
        let (lo, hi) = kin.stroke(i);
        let (lo, hi) = (lo + CALIBRATION_END_MARGIN_M, hi - CALIBRATION_END_MARGIN_M);
        let away = if target[i] >= start[i] { -cal } else { cal };
        let c = start[i] + away;
        let c = if (lo..=hi).contains(&c) {
            c
        } else {
            start[i] - away
        };
        c.clamp(lo, hi.max(lo))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::machine::MachineDescription;

    #[test]
    fn profile_integrates() {
        let p = Profile::new(2.7, 0.3, 0.3);
        let (d, v, a) = p.eval(p.total);
        assert!((d - 2.7).abs() < 1e-12 && v.abs() < 1e-12 && a.abs() < 1e-12);
        // Speed is the derivative of distance, acceleration the derivative of speed.
        for k in 1..100 {
            let t = p.total * k as f64 / 100.0;
            let h = 1e-6;
            let (d1, v1, _) = p.eval(t + h);
            let (d0, v0, _) = p.eval(t - h);
            let (_, v, a) = p.eval(t);
            assert!(((d1 - d0) / (2.0 * h) - v).abs() < 1e-6);
            assert!(((v1 - v0) / (2.0 * h) - a).abs() < 1e-4);
            assert!(v <= 0.3 + 1e-12 && a.abs() <= 0.3 + 1e-9);
        }
        // Short strokes never reach cruise speed but keep the acceleration limit.
        let s = Profile::new(0.01, 0.3, 0.3);
        assert!(s.v < 0.3 && (s.eval(s.total).0 - 0.01).abs() < 1e-12);
    }

    #[test]
    fn task_toml_round_trip_and_unknown_key() {
        let t: TaskConfig = toml::from_str(
            "kind = \"sloping\"\nz_start = -1.6\nx_start = 6.7\nx_end = 4.0\nslope_percent = 20.0\n\
             speed = 0.3\naccel = 0.3\nbucket_angle = -0.8\nstrokes = 2\npause = 1.0\n",
        )
        .unwrap();
        assert!(matches!(t, TaskConfig::Sloping { strokes: 2, .. }));
        let e = toml::from_str::<TaskConfig>(
            "kind = \"leveling\"\nz = -1.6\nx_start = 6.7\nx_end = 4.0\nspeed = 0.3\naccel = 0.3\n\
             bucket_angle = -0.8\nstrokes = 2\npause = 1.0\nsped = 3\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("sped"), "{e}");
    }

    #[test]
    fn stroke_counts_and_pauses_are_bounded() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let start = kin.inverse(Pose::new(6.0, -1.0, -0.8)).unwrap();
        for (strokes, pause, key) in [
            (usize::MAX, 1.0, "strokes"),
            (MAX_STROKES + 1, 1.0, "strokes"),
            (2, 1e300, "pause"),
        ] {
            let mut t = TaskConfig::default_leveling();
            if let TaskConfig::Leveling {
                strokes: s,
                pause: p,
                ..
            } = &mut t
            {
                *s = strokes;
                *p = pause;
            }
            match Trajectory::plan(&t, &kin, start) {
                Err(TrajectoryError::Invalid { key: k, .. }) => assert_eq!(k, key),
                other => panic!("strokes {strokes}, pause {pause}: {other:?}"),
            }
        }
    }

    #[test]
    fn bad_tasks_are_refused() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let start = kin.inverse(Pose::new(6.0, -1.0, -0.8)).unwrap();
        let mut t = TaskConfig::default_leveling();
        if let TaskConfig::Leveling { speed, .. } = &mut t {
            *speed = f64::NAN;
        }
        assert!(matches!(
            Trajectory::plan(&t, &kin, start),
            Err(TrajectoryError::Invalid { key: "speed", .. })
        ));
        let mut t = TaskConfig::default_leveling();
        if let TaskConfig::Leveling { x_start, .. } = &mut t {
            *x_start = 9.5;
        }
        assert!(matches!(
            Trajectory::plan(&t, &kin, start),
            Err(TrajectoryError::Unreachable { .. })
        ));
    }

    /// `validate` (what a stack checks at load) names the key of the file.
    #[test]
    fn validate_names_the_keys_of_the_file() {
        let key = |t: TaskConfig| match t.validate() {
            Err(TrajectoryError::Invalid { key, .. }) => key,
            other => panic!("expected Invalid, got {other:?}"),
        };
        let sloping = |f: fn(&mut TaskConfig)| {
            let mut t = TaskConfig::default_sloping();
            f(&mut t);
            t
        };
        let nan_start = sloping(|t| {
            if let TaskConfig::Sloping { z_start, .. } = t {
                *z_start = f64::NAN;
            }
        });
        assert_eq!(key(nan_start), "z_start");
        let nan_slope = sloping(|t| {
            if let TaskConfig::Sloping { slope_percent, .. } = t {
                *slope_percent = f64::NAN;
            }
        });
        assert_eq!(key(nan_slope), "slope_percent");
        assert!(TaskConfig::default_leveling().validate().is_ok());
    }

    /// The calibration excursion moves every cylinder away from the approach's direction
    /// first, so each is seen moving both ways before the first stroke; 0 leaves it out.
    #[test]
    fn the_calibration_excursion_moves_every_cylinder_both_ways_before_the_first_stroke() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let start = [0, 1, 2].map(|i| {
            let (lo, hi) = kin.stroke(i);
            0.5 * (lo + hi)
        });
        let with = Trajectory::plan(&TaskConfig::default_leveling(), &kin, start).expect("plan");
        let mut t = TaskConfig::default_leveling();
        if let TaskConfig::Leveling { calibration_m, .. } = &mut t {
            *calibration_m = 0.0;
        }
        let without = Trajectory::plan(&t, &kin, start).expect("plan");
        let first = |tr: &Trajectory| tr.tracking_windows().next().expect("a stroke").0;
        assert!(first(&with) > first(&without) + 1.0);
        for (tr, both) in [(&with, true), (&without, false)] {
            let (mut up, mut down) = ([false; 3], [false; 3]);
            let mut k = 0.0;
            while k < first(tr) {
                let r = tr.sample(k);
                for i in 0..3 {
                    up[i] |= r.v[i] > 0.004;
                    down[i] |= r.v[i] < -0.004;
                }
                k += 0.01;
            }
            for i in 0..3 {
                assert_eq!(
                    up[i] && down[i],
                    both,
                    "cylinder {i}: up {} down {}",
                    up[i],
                    down[i]
                );
            }
        }
        // Never closer than the margin to a stroke end.
        let c = calibration_pose(&kin, start, start, MAX_CALIBRATION_M * 10.0);
        for i in 0..3 {
            let (lo, hi) = kin.stroke(i);
            assert!(
                c[i] >= lo + CALIBRATION_END_MARGIN_M - 1e-12
                    && c[i] <= hi - CALIBRATION_END_MARGIN_M + 1e-12
            );
        }
        let mut bad = TaskConfig::default_leveling();
        if let TaskConfig::Leveling { calibration_m, .. } = &mut bad {
            *calibration_m = f64::NAN;
        }
        assert!(matches!(
            bad.validate(),
            Err(TrajectoryError::Invalid {
                key: "calibration_m",
                ..
            })
        ));
    }

    fn leveling(f: impl FnOnce(&mut f64, &mut f64, &mut usize, &mut f64, &mut f64)) -> TaskConfig {
        let mut t = TaskConfig::default_leveling();
        if let TaskConfig::Leveling {
            speed,
            accel,
            strokes,
            pause,
            approach_speed,
            ..
        } = &mut t
        {
            f(speed, accel, strokes, pause, approach_speed);
        }
        t
    }

    /// `speed = 1e-9` (or the most strokes with the longest pauses) once planned a plan of
    /// years, sampled every 10 ms, in the planner's first tick: refused, naming the key.
    #[test]
    fn plans_longer_than_a_day_are_refused_naming_the_key() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let start = kin.inverse(Pose::new(6.0, -1.0, -0.8)).unwrap();
        let cases: [(TaskConfig, &str); 5] = [
            (leveling(|v, _, _, _, _| *v = 1e-9), "speed"),
            (leveling(|v, _, _, _, _| *v = 5e-324), "speed"),
            (leveling(|_, a, _, _, _| *a = 1e-300), "accel"),
            (
                leveling(|_, _, n, p, _| (*n, *p) = (MAX_STROKES, MAX_PAUSE_S)),
                "strokes",
            ),
            (leveling(|_, _, _, _, av| *av = 1e-9), "approach_speed"),
        ];
        for (task, key) in cases {
            match Trajectory::plan(&task, &kin, start) {
                Err(TrajectoryError::Invalid { key: k, reason }) => {
                    assert_eq!(k, key, "{reason}");
                    assert!(reason.contains("86400"), "{reason}");
                }
                other => panic!("{key}: {other:?}"),
            }
        }
        // The approach needs the start lengths, so only planning sees it; the rest `validate`
        // (the stack's load) already refuses.
        assert!(leveling(|_, _, _, _, av| *av = 1e-9).validate().is_ok());
        assert!(leveling(|v, _, _, _, _| *v = 1e-9).validate().is_err());
    }

    /// Planning samples the approach and one stroke each way, not the whole plan: a plan of
    /// nearly a day costs what the default one does.
    #[test]
    fn planning_cost_does_not_grow_with_the_plan() {
        let kin = Kinematics::new(&MachineDescription::default_machine());
        let start = kin.inverse(Pose::new(6.0, -1.0, -0.8)).unwrap();
        let short = Trajectory::plan(&TaskConfig::default_leveling(), &kin, start).unwrap();
        let long_task = leveling(|_, _, n, p, _| (*n, *p) = (4000, 10.0));
        let long = Trajectory::plan(&long_task, &kin, start).unwrap();
        assert!(long.duration() > 70_000.0, "{}", long.duration());
        let (peak_short, n_short) = short.find_peak_speeds();
        let (peak_long, n_long) = long.find_peak_speeds();
        // Approach plus two strokes of about 10 s, every 10 ms.
        assert!((2000..4000).contains(&n_short), "{n_short}");
        assert_eq!(n_long, n_short);
        for i in 0..3 {
            assert!(
                (peak_long[i] - peak_short[i]).abs() < 1e-12,
                "{peak_long:?} {peak_short:?}"
            );
        }
        // The same peaks as sampling the whole plan every 10 ms (what planning did before).
        let mut full = [0.0f64; 3];
        let mut t = 0.0;
        while t <= short.duration() {
            let r = short.sample(t);
            for i in 0..3 {
                full[i] = full[i].max(r.v[i].abs());
            }
            t += 0.01;
        }
        for i in 0..3 {
            let rel = (peak_short[i] - full[i]).abs() / full[i];
            // Two 10 ms grids shifted against each other near a smooth maximum.
            assert!(rel < 1e-3, "cylinder {i}: {} vs {}", peak_short[i], full[i]);
        }
    }
}
