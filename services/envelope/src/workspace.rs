//! The envelope's geometric part: the machine description's `[workspace]`.

use excavator::{Kinematics, MachineDescription, Workspace, CYLINDERS};
use shm_types::{ENVELOPE_CAB, ENVELOPE_GROUND, ENVELOPE_REACH, ENVELOPE_STROKE};

/// Where a pose leaves the workspace (the first violation found).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Violation {
    /// A cylinder is closer to a stroke end than the margin.
    #[error(
        "the {cylinder} cylinder at {length:.3} m is within {margin:.3} m of its stroke end {end:.3} m (workspace.stroke_margin_m)"
    )]
    Stroke {
        /// The cylinder.
        cylinder: &'static str,
        /// Its length [m].
        length: f64,
        /// The stroke end it is near [m].
        end: f64,
        /// The margin [m].
        margin: f64,
    },
    /// The TCP is below the ground plane.
    #[error("the TCP at z = {z:.3} m is below the ground plane z = {ground:.3} m (workspace.ground_z_m)")]
    Ground {
        /// TCP height [m].
        z: f64,
        /// The plane (with the check's margin) [m].
        ground: f64,
    },
    /// The TCP or the bucket pin is inside the cab's box.
    #[error(
        "the {point} at (x, z) = ({x:.3}, {z:.3}) m is inside the cab's box (workspace.cab_x_m, workspace.cab_z_m)"
    )]
    Cab {
        /// `TCP` or `bucket pin`.
        point: &'static str,
        /// Its x [m].
        x: f64,
        /// Its z [m].
        z: f64,
    },
    /// The TCP is farther out than the reach.
    #[error(
        "the TCP at x = {x:.3} m is beyond the reach x = {reach:.3} m (workspace.reach_max_m)"
    )]
    Reach {
        /// TCP x [m].
        x: f64,
        /// The reach (with the check's margin) [m].
        reach: f64,
    },
    /// The lengths are no pose of the machine (non-finite or off the strokes).
    #[error("the lengths {s:?} m are not a pose of this machine")]
    NotAPose {
        /// The lengths [m].
        s: [f64; 3],
    },
}

impl Violation {
    /// The `ENVELOPE_*` bit of this violation.
    pub fn flag(&self) -> u32 {
        match self {
            Violation::Stroke { .. } | Violation::NotAPose { .. } => ENVELOPE_STROKE,
            Violation::Ground { .. } => ENVELOPE_GROUND,
            Violation::Cab { .. } => ENVELOPE_CAB,
            Violation::Reach { .. } => ENVELOPE_REACH,
        }
    }
}

/// A point of the linkage the workspace constrains, and how it moves per cylinder length.
struct Point {
    x: f64,
    z: f64,
    /// d(x, z)/ds_i.
    d: [[f64; 2]; 3],
}

/// The workspace of one machine, as a check of poses and of the motions commands would cause.
/// Allocation free.
#[derive(Debug, Clone)]
pub struct WorkspaceCheck {
    kin: Kinematics,
    ws: Workspace,
    /// Added to every bound, inward [m]: 0 for the controllers, the exciter's guard margin.
    margin: f64,
    l3: f64,
}

impl WorkspaceCheck {
    /// The workspace of `machine` (validated), exactly as described.
    pub fn new(machine: &MachineDescription) -> Self {
        WorkspaceCheck {
            kin: Kinematics::new(machine),
            ws: machine.workspace.clone(),
            margin: 0.0,
            l3: machine.geometry.bucket_length_m,
        }
    }

    /// The workspace shrunk by `margin_m` [m] on every side (ground, cab, reach; the stroke
    /// margin grows by it): for a process that must stay inside it, not only turn back once out.
    pub fn with_margin(mut self, margin_m: f64) -> Self {
        if margin_m.is_finite() && margin_m > 0.0 {
            self.margin = margin_m;
        }
        self
    }

    /// The kinematics it computes with.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kin
    }

    fn stroke_margin(&self) -> f64 {
        self.ws.stroke_margin_m + self.margin
    }

    /// The pose `s` [m] inside the workspace, or its first violation.
    pub fn check_pose(&self, s: [f64; 3]) -> Result<(), Violation> {
        if self.kin.check_strokes(s).is_err() {
            return Err(Violation::NotAPose { s });
        }
        let m = self.stroke_margin();
        for (i, cylinder) in CYLINDERS.iter().enumerate() {
            let (lo, hi) = self.kin.stroke(i);
            for end in [lo, hi] {
                if (s[i] - end).abs() < m {
                    return Err(Violation::Stroke {
                        cylinder,
                        length: s[i],
                        end,
                        margin: m,
                    });
                }
            }
        }
        let (tcp, pin) = match self.points(s) {
            Some(p) => p,
            None => return Err(Violation::NotAPose { s }),
        };
        let ground = self.ws.ground_z_m + self.margin;
        if tcp.z < ground {
            return Err(Violation::Ground { z: tcp.z, ground });
        }
        let reach = self.ws.reach_max_m - self.margin;
        if tcp.x > reach {
            return Err(Violation::Reach { x: tcp.x, reach });
        }
        for (point, p) in [("TCP", &tcp), ("bucket pin", &pin)] {
            if self.cab_face(p).is_some() {
                return Err(Violation::Cab {
                    point,
                    x: p.x,
                    z: p.z,
                });
            }
        }
        Ok(())
    }

    /// The `ENVELOPE_*` bits of every violation of the measured pose `s` [m] that a command `u`
    /// [%] on cylinder `i` would deepen (0: the command may pass). A command toward a stroke
    /// end inside the margin deepens it; for the TCP and the bucket pin, the sign of the
    /// cylinder's contribution to the violated coordinate decides (d/ds_i through the
    /// kinematics, times the sign of `u`: a command extends the cylinder when > 0). A pose the
    /// kinematics cannot evaluate blocks every command (`ENVELOPE_STROKE`). Allocation free.
    pub fn blocks(&self, s: [f64; 3], i: usize, u: f64) -> u32 {
        if u == 0.0 || !u.is_finite() || i >= 3 {
            return 0;
        }
        if s.iter().any(|x| !x.is_finite()) {
            return ENVELOPE_STROKE;
        }
        let dir = u.signum();
        let mut flags = 0;
        let (lo, hi) = self.kin.stroke(i);
        let m = self.stroke_margin();
        if (s[i] < lo + m && dir < 0.0) || (s[i] > hi - m && dir > 0.0) {
            flags |= ENVELOPE_STROKE;
        }
        // Readings a little beyond a stroke end (noise, the sensor margin) are still a pose.
        let (tcp, pin) = match self.points(self.kin.clamp_strokes(s)) {
            Some(p) => p,
            None => return flags | ENVELOPE_STROKE,
        };
        // A contribution below this [m per m of stroke] is none (the bucket cylinder does not
        // move its own pin; rounding leaves ±1e-17).
        const NONE: f64 = 1e-9;
        if tcp.z < self.ws.ground_z_m + self.margin && tcp.d[i][1] * dir < -NONE {
            flags |= ENVELOPE_GROUND;
        }
        if tcp.x > self.ws.reach_max_m - self.margin && tcp.d[i][0] * dir > NONE {
            flags |= ENVELOPE_REACH;
        }
        for p in [&tcp, &pin] {
            if let Some(inward) = self.cab_face(p) {
                let deeper = (p.d[i][0] * inward[0] + p.d[i][1] * inward[1]) * dir;
                if deeper > NONE {
                    flags |= ENVELOPE_CAB;
                }
            }
        }
        flags
    }

    /// The TCP and the bucket pin with their derivatives by the cylinder lengths; `None` when
    /// the kinematics cannot evaluate `s`.
    fn points(&self, s: [f64; 3]) -> Option<(Point, Point)> {
        let pose = self.kin.forward(s).ok()?;
        let j = self.kin.cylinder_jacobian(s).ok()?;
        let (sin, cos) = pose.phi.sin_cos();
        let tcp = Point {
            x: pose.x,
            z: pose.z,
            d: std::array::from_fn(|i| [j[(0, i)], j[(1, i)]]),
        };
        // Bucket pin = TCP − L3·(cos φ, sin φ).
        let pin = Point {
            x: pose.x - self.l3 * cos,
            z: pose.z - self.l3 * sin,
            d: std::array::from_fn(|i| {
                [
                    j[(0, i)] + self.l3 * sin * j[(2, i)],
                    j[(1, i)] - self.l3 * cos * j[(2, i)],
                ]
            }),
        };
        Some((tcp, pin))
    }

    /// For a point inside the cab's box (grown by the margin), the inward normal of the face it
    /// is nearest to (moving along it goes deeper in); `None` outside.
    fn cab_face(&self, p: &Point) -> Option<[f64; 2]> {
        let m = self.margin;
        let [x0, x1] = [self.ws.cab_x_m[0] - m, self.ws.cab_x_m[1] + m];
        let [z0, z1] = [self.ws.cab_z_m[0] - m, self.ws.cab_z_m[1] + m];
        if !(p.x > x0 && p.x < x1 && p.z > z0 && p.z < z1) {
            return None;
        }
        let faces = [
            (p.x - x0, [1.0, 0.0]),
            (x1 - p.x, [-1.0, 0.0]),
            (p.z - z0, [0.0, 1.0]),
            (z1 - p.z, [0.0, -1.0]),
        ];
        let mut best = faces[0];
        for f in &faces[1..] {
            if f.0 < best.0 {
                best = *f;
            }
        }
        Some(best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped description with a workspace that acts: ground 2 m below the boom foot, a
    /// cab box behind it, a 7 m reach.
    pub(crate) fn tight() -> MachineDescription {
        let mut m = MachineDescription::default_machine();
        m.workspace = Workspace {
            stroke_margin_m: 0.03,
            ground_z_m: -2.0,
            cab_x_m: [-3.0, 1.6],
            cab_z_m: [-1.0, 2.5],
            reach_max_m: 7.0,
        };
        m
    }

    fn at(kin: &Kinematics, x: f64, z: f64, phi: f64) -> [f64; 3] {
        kin.inverse(excavator::Pose::new(x, z, phi))
            .expect("reachable")
    }

    #[test]
    fn a_pose_below_the_ground_is_a_violation_and_only_motions_further_down_are_blocked() {
        let w = WorkspaceCheck::new(&tight());
        let kin = w.kinematics().clone();
        let inside = at(&kin, 5.5, -1.6, -0.8);
        assert_eq!(w.check_pose(inside), Ok(()));
        let below = at(&kin, 5.5, -2.2, -0.8);
        assert!(matches!(w.check_pose(below), Err(Violation::Ground { .. })));
        // Which direction of each cylinder lowers the TCP here: from the kinematics.
        let j = kin.cylinder_jacobian(below).unwrap();
        for i in 0..3 {
            let down = if j[(1, i)] > 0.0 { -50.0 } else { 50.0 };
            assert_eq!(w.blocks(below, i, down), ENVELOPE_GROUND, "cylinder {i}");
            assert_eq!(w.blocks(below, i, -down), 0, "cylinder {i} lifts the TCP");
            assert_eq!(w.blocks(inside, i, down), 0, "inside, nothing is blocked");
        }
        // The boom lifts the TCP: raising it is always allowed.
        assert!(j[(1, 0)] > 0.0);
    }

    /// Boom high, arm fully in, bucket dumped: the bucket pin close in.
    fn folded(kin: &Kinematics) -> [f64; 3] {
        let end = |i: usize, f: f64| {
            let (lo, hi) = kin.stroke(i);
            lo + f * (hi - lo)
        };
        [end(0, 0.9), end(1, 0.95), end(2, 0.1)]
    }

    #[test]
    fn the_cab_box_holds_the_bucket_pin_too() {
        let mut m = tight();
        let kin = Kinematics::new(&m);
        let s = folded(&kin);
        let pose = kin.forward(s).unwrap();
        let l3 = m.geometry.bucket_length_m;
        let pin = (pose.x - l3 * pose.phi.cos(), pose.z - l3 * pose.phi.sin());
        // A cab whose front face is 0.1 m ahead of the pin, the TCP outside it.
        m.workspace.cab_x_m = [pin.0 - 2.0, pin.0 + 0.1];
        m.workspace.cab_z_m = [pin.1 - 0.5, pin.1 + 2.0];
        assert!(
            pose.x > pin.0 + 0.1 || pose.z < pin.1 - 0.5,
            "TCP {pose:?} outside"
        );
        let w = WorkspaceCheck::new(&m);
        let e = w.check_pose(s).unwrap_err();
        assert!(
            matches!(
                e,
                Violation::Cab {
                    point: "bucket pin",
                    ..
                }
            ),
            "{e}"
        );
        // Nearest is the front face (inward: −x): the command directions that move the pin
        // toward −x are blocked, the others pass.
        let j = kin.cylinder_jacobian(s).unwrap();
        let mut blocked = 0;
        for i in 0..3 {
            let dx = j[(0, i)] + l3 * pose.phi.sin() * j[(2, i)];
            for u in [40.0, -40.0] {
                let deeper = dx * u < -1e-9;
                assert_eq!(
                    w.blocks(s, i, u) & ENVELOPE_CAB != 0,
                    deeper,
                    "cylinder {i}, u {u}"
                );
                blocked += usize::from(deeper);
            }
        }
        // The boom and the arm move the pin, one direction of each deeper in; the bucket
        // cylinder does not move its own pin.
        assert_eq!(blocked, 2);
    }

    #[test]
    fn strokes_and_reach_and_bad_readings() {
        let w = WorkspaceCheck::new(&tight());
        let kin = w.kinematics().clone();
        let mid: [f64; 3] = std::array::from_fn(|i| {
            let (lo, hi) = kin.stroke(i);
            0.5 * (lo + hi)
        });
        let (lo, hi) = kin.stroke(1);
        let near_lo = [mid[0], lo + 0.01, mid[2]];
        assert!(matches!(
            w.check_pose(near_lo),
            Err(Violation::Stroke {
                cylinder: "arm",
                ..
            })
        ));
        assert_eq!(
            w.blocks(near_lo, 1, -20.0) & ENVELOPE_STROKE,
            ENVELOPE_STROKE
        );
        assert_eq!(w.blocks(near_lo, 1, 20.0) & ENVELOPE_STROKE, 0);
        let near_hi = [mid[0], hi - 0.01, mid[2]];
        assert_eq!(
            w.blocks(near_hi, 1, 20.0) & ENVELOPE_STROKE,
            ENVELOPE_STROKE
        );
        assert_eq!(w.blocks(near_hi, 1, -20.0) & ENVELOPE_STROKE, 0);
        // Beyond the reach: the arm pushing out (retracting) goes further.
        let far = at(&kin, 7.3, -1.0, -0.8);
        assert!(matches!(w.check_pose(far), Err(Violation::Reach { .. })));
        let j = kin.cylinder_jacobian(far).unwrap();
        let out = if j[(0, 1)] > 0.0 { 30.0 } else { -30.0 };
        assert_eq!(w.blocks(far, 1, out) & ENVELOPE_REACH, ENVELOPE_REACH);
        assert_eq!(w.blocks(far, 1, -out) & ENVELOPE_REACH, 0);
        // No reading: nothing moves; no command: nothing is blocked.
        assert_eq!(
            w.blocks([f64::NAN, mid[1], mid[2]], 0, 10.0),
            ENVELOPE_STROKE
        );
        assert_eq!(w.blocks(near_lo, 1, 0.0), 0);
        assert!(matches!(
            w.check_pose([9.0; 3]),
            Err(Violation::NotAPose { .. })
        ));
    }

    #[test]
    fn a_margin_shrinks_every_bound() {
        let kin = WorkspaceCheck::new(&tight()).kinematics().clone();
        let s = at(&kin, 5.5, -1.95, -0.8);
        assert_eq!(WorkspaceCheck::new(&tight()).check_pose(s), Ok(()));
        let w = WorkspaceCheck::new(&tight()).with_margin(0.1);
        assert!(matches!(w.check_pose(s), Err(Violation::Ground { .. })));
    }

    /// The shipped (simulated) descriptions say their workspace never acts: everything the
    /// linkage reaches, on a grid over the strokes (inside the stroke margin), is inside it,
    /// also shrunk by the exciter's guard margin of `configs/collect.toml` (0.06 m).
    #[test]
    fn the_shipped_workspaces_hold_everything_the_linkage_reaches() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/machines");
        for name in ["xcav11", "xcav12", "xcav14"] {
            let m = MachineDescription::load(&dir.join(format!("{name}.toml"))).unwrap();
            let w = WorkspaceCheck::new(&m).with_margin(0.06);
            let kin = w.kinematics().clone();
            let margin = m.workspace.stroke_margin_m + 0.06 + 1e-9;
            let n = 24;
            for a in 0..=n {
                for b in 0..=n {
                    for c in 0..=n {
                        let s: [f64; 3] = std::array::from_fn(|i| {
                            let (lo, hi) = kin.stroke(i);
                            let t = [a, b, c][i] as f64 / n as f64;
                            lo + margin + t * (hi - lo - 2.0 * margin)
                        });
                        assert_eq!(w.check_pose(s), Ok(()), "{name} at {s:?}");
                    }
                }
            }
        }
    }
}
