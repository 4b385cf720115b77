//! Planar boom / arm / bucket kinematics in the boom-foot frame (x forward, z up).
//!
//! Joint angles: θ1 boom from horizontal, θ2 arm relative to boom, θ3 bucket relative to arm.
//! The TCP pose is (x, z, φ) with φ = θ1 + θ2 + θ3 the absolute angle of the bucket-pin → tip line.
//! Boom and arm cylinders act through one cosine-law triangle each, the bucket cylinder through a
//! four-bar (cylinder → rocker H → link → crank G on the bucket). All maps are closed form, so
//! nothing here allocates.

use crate::machine::{BucketLinkage, MachineDescription, Masses, TriangleCylinder, CYLINDERS};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use thiserror::Error;

/// Standard gravity [m/s²].
pub const GRAVITY: f64 = 9.81;

/// Stroke tolerance: lengths this far outside the stroke still count as inside (rounding).
const STROKE_TOL: f64 = 1e-9;

/// TCP pose in the boom-foot frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Horizontal reach [m].
    pub x: f64,
    /// Height relative to the boom foot [m].
    pub z: f64,
    /// Absolute bucket angle (bucket pin → tip, from horizontal) [rad].
    pub phi: f64,
}

impl Pose {
    /// Construct a pose.
    pub fn new(x: f64, z: f64, phi: f64) -> Self {
        Pose { x, z, phi }
    }
    fn is_finite(&self) -> bool {
        self.x.is_finite() && self.z.is_finite() && self.phi.is_finite()
    }
}

/// Kinematics failures.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum KinematicsError {
    /// A cylinder length is outside its stroke.
    #[error("{cylinder} cylinder length {length:.4} m outside its stroke [{min:.4}, {max:.4}] m")]
    OutOfStroke {
        /// Cylinder name.
        cylinder: &'static str,
        /// Requested length [m].
        length: f64,
        /// Stroke minimum [m].
        min: f64,
        /// Stroke maximum [m].
        max: f64,
    },
    /// The wrist point is out of reach of boom + arm.
    #[error("pose ({x:.3}, {z:.3}) m is out of reach")]
    Unreachable {
        /// Requested x [m].
        x: f64,
        /// Requested z [m].
        z: f64,
    },
    /// The bucket four-bar cannot be assembled for this angle.
    #[error("bucket angle {theta3:.3} rad cannot be reached by the four-bar")]
    LinkageUnreachable {
        /// Relative bucket angle [rad].
        theta3: f64,
    },
    /// NaN or infinite input.
    #[error("non-finite input")]
    NonFinite,
    /// Jacobian not invertible even with damping.
    #[error("singular Jacobian")]
    Singular,
}

/// Cosine-law cylinder.
#[derive(Debug, Clone, Copy)]
struct Triangle {
    a: f64,
    b: f64,
    sign: f64,
    offset: f64,
    min: f64,
    max: f64,
}

impl Triangle {
    fn new(t: &TriangleCylinder) -> Self {
        Triangle {
            a: t.a_m,
            b: t.b_m,
            sign: t.angle_sign,
            offset: t.angle_offset_deg.to_radians(),
            min: t.stroke_min_m,
            max: t.stroke_max_m,
        }
    }
    fn angle(&self, l: f64) -> f64 {
        let c = ((self.a * self.a + self.b * self.b - l * l) / (2.0 * self.a * self.b))
            .clamp(-1.0, 1.0);
        (c.acos() - self.offset) / self.sign
    }
    fn length(&self, theta: f64) -> f64 {
        let psi = self.sign * theta + self.offset;
        (self.a * self.a + self.b * self.b - 2.0 * self.a * self.b * psi.cos())
            .max(0.0)
            .sqrt()
    }
    fn rate(&self, theta: f64) -> f64 {
        let psi = self.sign * theta + self.offset;
        let l = self.length(theta).max(1e-12);
        self.a * self.b * psi.sin() * self.sign / l
    }
}

type P2 = [f64; 2];

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}
fn dot(a: P2, b: P2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn perp(a: P2) -> P2 {
    [-a[1], a[0]]
}
fn norm(a: P2) -> f64 {
    dot(a, a).sqrt()
}
fn wrap(a: f64) -> f64 {
    let mut x = (a + PI) % (2.0 * PI);
    if x < 0.0 {
        x += 2.0 * PI;
    }
    x - PI
}

/// Intersection of the circles (c1, r1) and (c2, r2); `branch` (±1) picks the side of c1→c2.
fn circle_intersection(c1: P2, r1: f64, c2: P2, r2: f64, branch: f64) -> Option<P2> {
    let d = sub(c2, c1);
    let dist = norm(d);
    if dist < 1e-12 {
        return None;
    }
    let a = (r1 * r1 - r2 * r2 + dist * dist) / (2.0 * dist);
    let h2 = r1 * r1 - a * a;
    if h2 < 0.0 {
        return None;
    }
    let h = h2.sqrt();
    let (ux, uy) = (d[0] / dist, d[1] / dist);
    Some([
        c1[0] + a * ux - branch * h * uy,
        c1[1] + a * uy + branch * h * ux,
    ])
}

/// Bucket four-bar.
#[derive(Debug, Clone, Copy)]
struct Linkage {
    e: P2,
    f: P2,
    rf: f64,
    rl: f64,
    rg: f64,
    offset: f64,
    rb: f64,
    cb: f64,
    /// Branch of H when solved from G (inverse); found by matching the forward solution.
    ib: f64,
    /// Crank angle at mid-stroke, to unwrap atan2 continuously.
    g_mid: f64,
    min: f64,
    max: f64,
}

impl Linkage {
    fn raw(b: &BucketLinkage) -> Self {
        Linkage {
            e: b.cylinder_base_m,
            f: b.rocker_pivot_m,
            rf: b.rocker_length_m,
            rl: b.link_length_m,
            rg: b.crank_length_m,
            offset: b.tip_offset_deg.to_radians(),
            rb: b.rocker_branch as f64,
            cb: b.crank_branch as f64,
            ib: 1.0,
            g_mid: 0.0,
            min: b.stroke_min_m,
            max: b.stroke_max_m,
        }
    }

    /// Resolve the inverse branch and the unwrap reference; `Err` if the mid-stroke fails.
    fn build(b: &BucketLinkage) -> Result<Self, String> {
        let mut lk = Linkage::raw(b);
        let mid = 0.5 * (lk.min + lk.max);
        let (h, g) = lk.points(mid).ok_or("cannot assemble at mid-stroke")?;
        lk.g_mid = g[1].atan2(g[0]);
        let pick =
            |br: f64| circle_intersection(lk.f, lk.rf, g, lk.rl, br).map(|hh| norm(sub(hh, h)));
        let e_pos = pick(1.0).unwrap_or(f64::INFINITY);
        let e_neg = pick(-1.0).unwrap_or(f64::INFINITY);
        lk.ib = if e_pos <= e_neg { 1.0 } else { -1.0 };
        Ok(lk)
    }

    /// Rocker tip H and crank point G for cylinder length `l`.
    fn points(&self, l: f64) -> Option<(P2, P2)> {
        let h = circle_intersection(self.e, l, self.f, self.rf, self.rb)?;
        let g = circle_intersection(h, self.rl, [0.0, 0.0], self.rg, self.cb)?;
        Some((h, g))
    }

    fn crank_angle(&self, g: P2) -> f64 {
        self.g_mid + wrap(g[1].atan2(g[0]) - self.g_mid)
    }

    /// θ3 for cylinder length `l`.
    fn angle(&self, l: f64) -> Option<f64> {
        let (_, g) = self.points(l)?;
        Some(self.crank_angle(g) + self.offset)
    }

    fn h_from_angle(&self, theta3: f64) -> Option<(P2, P2)> {
        let ga = theta3 - self.offset;
        let g = [self.rg * ga.cos(), self.rg * ga.sin()];
        let h = circle_intersection(self.f, self.rf, g, self.rl, self.ib)?;
        Some((h, g))
    }

    /// Cylinder length for θ3.
    fn length(&self, theta3: f64) -> Option<f64> {
        let (h, _) = self.h_from_angle(theta3)?;
        Some(norm(sub(h, self.e)))
    }

    /// dL/dθ3 by velocity analysis of the four-bar.
    fn rate(&self, theta3: f64) -> Option<f64> {
        let (h, g) = self.h_from_angle(theta3)?;
        let gdot = perp(g); // dG/dθ3 for a crank rotating about O3
        let hg = sub(h, g);
        let hf = perp(sub(h, self.f));
        let den = dot(hg, hf);
        if den.abs() < 1e-12 {
            return None;
        }
        let omega = dot(hg, gdot) / den;
        let he = sub(h, self.e);
        Some(dot(he, hf) * omega / norm(he).max(1e-12))
    }
}

/// Validate a four-bar over its whole stroke: assembles, forward/inverse agree, monotone,
/// transmission angles away from toggle. Used by machine-file validation.
pub(crate) fn check_linkage(b: &BucketLinkage) -> Result<(), String> {
    let lk = Linkage::build(b)?;
    let n = 400;
    let mut prev: Option<f64> = None;
    let mut dir = 0.0;
    for k in 0..=n {
        let l = lk.min + (lk.max - lk.min) * k as f64 / n as f64;
        let (h, g) = lk
            .points(l)
            .ok_or_else(|| format!("cannot assemble at stroke length {l:.3} m"))?;
        // Transmission angles: cylinder vs rocker and link vs crank.
        let t1 = (dot(sub(h, lk.e), sub(h, lk.f)) / (l * lk.rf)).abs();
        let t2 = (dot(sub(h, g), [-g[0], -g[1]]) / (lk.rl * lk.rg)).abs();
        let lim = 10f64.to_radians().cos();
        if t1 > lim || t2 > lim {
            return Err(format!(
                "four-bar within 10° of toggle at stroke length {l:.3} m"
            ));
        }
        let th = lk.crank_angle(g) + lk.offset;
        let back = lk
            .length(th)
            .ok_or_else(|| format!("inverse fails at stroke length {l:.3} m"))?;
        if (back - l).abs() > 1e-6 {
            return Err(format!("inverse branch mismatch at stroke length {l:.3} m"));
        }
        if let Some(p) = prev {
            let d: f64 = th - p;
            if dir == 0.0 {
                dir = d.signum();
            } else if d.signum() != dir {
                return Err(format!(
                    "bucket angle not monotone at stroke length {l:.3} m"
                ));
            }
        }
        prev = Some(th);
    }
    Ok(())
}

/// Link masses for gravity loads.
#[derive(Debug, Clone, Copy)]
struct MassModel {
    m: [f64; 3],
    com: [f64; 3],
}

/// Kinematics of one machine, built from its [`MachineDescription`] geometry.
#[derive(Debug, Clone)]
pub struct Kinematics {
    l: [f64; 3],
    tri: [Triangle; 2],
    link: Linkage,
    /// Sign of θ2 (elbow branch) at mid-stroke of the arm cylinder.
    elbow: f64,
    /// θ3 at mid bucket stroke (unwrap reference for IK).
    theta3_mid: f64,
    mass: MassModel,
    /// DLS: damping switches on below this manipulability |det J| = L1·L2·|sin θ2|.
    w0: f64,
    /// DLS: maximum damping λ.
    lambda_max: f64,
}

impl Kinematics {
    /// Build from a validated machine description. The links are massless (no gravity loads)
    /// until [`Kinematics::with_masses`] gives them masses: only the simulator needs them.
    pub fn new(cfg: &MachineDescription) -> Self {
        let g = &cfg.geometry;
        let tri = [
            Triangle::new(&g.boom_cylinder),
            Triangle::new(&g.arm_cylinder),
        ];
        // Validation already proved the linkage assembles; fall back to the raw one otherwise.
        let link =
            Linkage::build(&g.bucket_linkage).unwrap_or_else(|_| Linkage::raw(&g.bucket_linkage));
        let arm_mid = tri[1].angle(0.5 * (tri[1].min + tri[1].max));
        let theta3_mid = link.angle(0.5 * (link.min + link.max)).unwrap_or(0.0);
        let l = [g.boom_length_m, g.arm_length_m, g.bucket_length_m];
        Kinematics {
            l,
            tri,
            link,
            elbow: if arm_mid < 0.0 { -1.0 } else { 1.0 },
            theta3_mid,
            mass: MassModel {
                m: [0.0; 3],
                com: [0.5; 3],
            },
            w0: l[0] * l[1] * 10f64.to_radians().sin(),
            lambda_max: 0.05,
        }
    }

    /// The same kinematics with the links' masses and centres of mass, for gravity loads and
    /// effective masses.
    pub fn with_masses(mut self, m: &Masses) -> Self {
        self.mass = MassModel {
            m: [m.boom_kg, m.arm_kg, m.bucket_kg],
            com: [m.boom_com, m.arm_com, m.bucket_com],
        };
        self
    }

    /// Link lengths [L1, L2, L3] [m].
    pub fn link_lengths(&self) -> [f64; 3] {
        self.l
    }

    /// Every cylinder at the middle of its stroke [m]: where a plant starts without a pose.
    pub fn mid_strokes(&self) -> [f64; 3] {
        [0, 1, 2].map(|i| {
            let (lo, hi) = self.stroke(i);
            0.5 * (lo + hi)
        })
    }

    /// Stroke (min, max) length of cylinder `i` [m].
    pub fn stroke(&self, i: usize) -> (f64, f64) {
        match i {
            0 | 1 => (self.tri[i].min, self.tri[i].max),
            _ => (self.link.min, self.link.max),
        }
    }

    /// Error unless every length is finite and inside its stroke.
    pub fn check_strokes(&self, s: [f64; 3]) -> Result<(), KinematicsError> {
        for (i, &si) in s.iter().enumerate() {
            if !si.is_finite() {
                return Err(KinematicsError::NonFinite);
            }
            let (min, max) = self.stroke(i);
            if si < min - STROKE_TOL || si > max + STROKE_TOL {
                return Err(KinematicsError::OutOfStroke {
                    cylinder: CYLINDERS[i],
                    length: si,
                    min,
                    max,
                });
            }
        }
        Ok(())
    }

    /// Clamp lengths into their strokes.
    pub fn clamp_strokes(&self, s: [f64; 3]) -> [f64; 3] {
        let mut out = s;
        for (i, o) in out.iter_mut().enumerate() {
            let (min, max) = self.stroke(i);
            *o = o.clamp(min, max);
        }
        out
    }

    /// Joint angles [θ1, θ2, θ3] for cylinder lengths inside their strokes.
    pub fn joint_angles(&self, s: [f64; 3]) -> Result<[f64; 3], KinematicsError> {
        self.check_strokes(s)?;
        Ok(self.joint_angles_clamped(s))
    }

    /// Joint angles after clamping the lengths into their strokes (always finite for finite input).
    pub fn joint_angles_clamped(&self, s: [f64; 3]) -> [f64; 3] {
        let s = self.clamp_strokes(s);
        let t3 = self.link.angle(s[2]).unwrap_or(self.theta3_mid);
        [self.tri[0].angle(s[0]), self.tri[1].angle(s[1]), t3]
    }

    /// Cylinder lengths for joint angles; error if outside the strokes.
    pub fn cylinder_lengths(&self, theta: [f64; 3]) -> Result<[f64; 3], KinematicsError> {
        if theta.iter().any(|t| !t.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let t3 = self.theta3_mid + wrap(theta[2] - self.theta3_mid);
        let s2 = self
            .link
            .length(t3)
            .ok_or(KinematicsError::LinkageUnreachable { theta3: theta[2] })?;
        let s = [
            self.tri[0].length(theta[0]),
            self.tri[1].length(theta[1]),
            s2,
        ];
        self.check_strokes(s)?;
        Ok(s)
    }

    /// Cylinder lengths for joint angles without the stroke check (a four-bar that cannot
    /// assemble gives the mid-stroke length). For sampling plans already checked at planning.
    pub fn cylinder_lengths_unchecked(&self, theta: [f64; 3]) -> [f64; 3] {
        let t3 = self.theta3_mid + wrap(theta[2] - self.theta3_mid);
        let s2 = self
            .link
            .length(t3)
            .unwrap_or(0.5 * (self.link.min + self.link.max));
        [
            self.tri[0].length(theta[0]),
            self.tri[1].length(theta[1]),
            s2,
        ]
    }

    /// Cylinder moment arms D = [dL_i/dθ_i] [m/rad].
    pub fn cylinder_rates(&self, theta: [f64; 3]) -> Result<[f64; 3], KinematicsError> {
        let d2 = self
            .link
            .rate(theta[2])
            .ok_or(KinematicsError::LinkageUnreachable { theta3: theta[2] })?;
        Ok([self.tri[0].rate(theta[0]), self.tri[1].rate(theta[1]), d2])
    }

    /// TCP pose for joint angles.
    pub fn forward_joints(&self, theta: [f64; 3]) -> Pose {
        let [l1, l2, l3] = self.l;
        let t12 = theta[0] + theta[1];
        let phi = t12 + theta[2];
        Pose {
            x: l1 * theta[0].cos() + l2 * t12.cos() + l3 * phi.cos(),
            z: l1 * theta[0].sin() + l2 * t12.sin() + l3 * phi.sin(),
            phi,
        }
    }

    /// Forward kinematics: cylinder lengths → TCP pose.
    pub fn forward(&self, s: [f64; 3]) -> Result<Pose, KinematicsError> {
        let th = self.joint_angles(s)?;
        Ok(self.forward_joints(th))
    }

    /// Forward kinematics after clamping into the strokes (for simulation state).
    pub fn forward_clamped(&self, s: [f64; 3]) -> Pose {
        self.forward_joints(self.joint_angles_clamped(s))
    }

    /// Analytic IK to joint angles (elbow branch of the machine); no stroke check.
    pub fn inverse_joints(&self, pose: Pose) -> Result<[f64; 3], KinematicsError> {
        if !pose.is_finite() {
            return Err(KinematicsError::NonFinite);
        }
        let [l1, l2, l3] = self.l;
        let wx = pose.x - l3 * pose.phi.cos();
        let wz = pose.z - l3 * pose.phi.sin();
        let c2 = (wx * wx + wz * wz - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if !(-1.0..=1.0).contains(&c2) {
            return Err(KinematicsError::Unreachable {
                x: pose.x,
                z: pose.z,
            });
        }
        let t2 = self.elbow * c2.acos();
        let t1 = wz.atan2(wx) - (l2 * t2.sin()).atan2(l1 + l2 * t2.cos());
        let t3 = pose.phi - t1 - t2;
        Ok([t1, t2, self.theta3_mid + wrap(t3 - self.theta3_mid)])
    }

    /// Analytic IK: TCP pose → cylinder lengths (error unless inside the strokes).
    pub fn inverse(&self, pose: Pose) -> Result<[f64; 3], KinematicsError> {
        let th = self.inverse_joints(pose)?;
        self.cylinder_lengths(th)
    }

    /// Pose Jacobian d(x, z, φ)/dθ.
    pub fn joint_jacobian(&self, theta: [f64; 3]) -> Matrix3<f64> {
        let [l1, l2, l3] = self.l;
        let (t1, t12, t123) = (
            theta[0],
            theta[0] + theta[1],
            theta[0] + theta[1] + theta[2],
        );
        let (s1, s12, s123) = (t1.sin(), t12.sin(), t123.sin());
        let (c1, c12, c123) = (t1.cos(), t12.cos(), t123.cos());
        Matrix3::new(
            -l1 * s1 - l2 * s12 - l3 * s123,
            -l2 * s12 - l3 * s123,
            -l3 * s123,
            l1 * c1 + l2 * c12 + l3 * c123,
            l2 * c12 + l3 * c123,
            l3 * c123,
            1.0,
            1.0,
            1.0,
        )
    }

    /// Pose Jacobian with respect to cylinder lengths, d(x, z, φ)/ds = J·D⁻¹.
    pub fn cylinder_jacobian(&self, s: [f64; 3]) -> Result<Matrix3<f64>, KinematicsError> {
        let th = self.joint_angles(s)?;
        let d = self.cylinder_rates(th)?;
        if d.iter().any(|x| x.abs() < 1e-9) {
            return Err(KinematicsError::Singular);
        }
        let dinv = Matrix3::from_diagonal(&Vector3::new(1.0 / d[0], 1.0 / d[1], 1.0 / d[2]));
        Ok(self.joint_jacobian(th) * dinv)
    }

    /// Joint rates for a pose rate: θ̇ = Jᵀ(JJᵀ + λ²I)⁻¹ẏ, λ > 0 only near the stretched arm.
    pub fn joint_velocity(
        &self,
        theta: [f64; 3],
        pose_rate: [f64; 3],
    ) -> Result<[f64; 3], KinematicsError> {
        if pose_rate.iter().any(|x| !x.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let j = self.joint_jacobian(theta);
        let w = (self.l[0] * self.l[1] * theta[1].sin()).abs();
        let lambda2 = if w >= self.w0 {
            0.0
        } else {
            self.lambda_max * self.lambda_max * (1.0 - (w / self.w0).powi(2))
        };
        let y = Vector3::from(pose_rate);
        let td = if lambda2 == 0.0 {
            j.try_inverse().ok_or(KinematicsError::Singular)? * y
        } else {
            let m = j * j.transpose() + Matrix3::identity() * lambda2;
            j.transpose() * m.try_inverse().ok_or(KinematicsError::Singular)? * y
        };
        Ok([td[0], td[1], td[2]])
    }

    /// Cylinder velocities for a TCP pose rate (ẋ, ż, φ̇): ṡ = D·θ̇ with DLS near singularity.
    pub fn cylinder_velocity(
        &self,
        s: [f64; 3],
        pose_rate: [f64; 3],
    ) -> Result<[f64; 3], KinematicsError> {
        let th = self.joint_angles(s)?;
        let td = self.joint_velocity(th, pose_rate)?;
        let d = self.cylinder_rates(th)?;
        Ok([d[0] * td[0], d[1] * td[1], d[2] * td[2]])
    }

    /// TCP pose rate for cylinder lengths and velocities.
    pub fn pose_rate(&self, s: [f64; 3], v: [f64; 3]) -> Result<[f64; 3], KinematicsError> {
        let jc = self.cylinder_jacobian(s)?;
        let r = jc * Vector3::from(v);
        Ok([r[0], r[1], r[2]])
    }

    /// One differential-IK step toward `target` (with feed-forward `target_rate`):
    /// ẏ = ẏ_d + K·(y_d − y), DLS near singularity, cylinder speeds clipped to `v_max`
    /// (uniform scaling keeps the direction), lengths clamped to the strokes.
    /// Returns (next lengths, cylinder velocities used).
    pub fn differential_ik_step(
        &self,
        s: [f64; 3],
        target: Pose,
        target_rate: [f64; 3],
        gain: f64,
        v_max: [f64; 3],
        dt: f64,
    ) -> Result<([f64; 3], [f64; 3]), KinematicsError> {
        let y = self.forward(s)?;
        let e = [target.x - y.x, target.z - y.z, wrap(target.phi - y.phi)];
        let rate = [
            target_rate[0] + gain * e[0],
            target_rate[1] + gain * e[1],
            target_rate[2] + gain * e[2],
        ];
        let mut v = self.cylinder_velocity(s, rate)?;
        let mut scale: f64 = 1.0;
        for i in 0..3 {
            if v[i].abs() > v_max[i] && v_max[i] > 0.0 {
                scale = scale.min(v_max[i] / v[i].abs());
            }
        }
        for vi in v.iter_mut() {
            *vi *= scale;
        }
        let next = self.clamp_strokes([s[0] + v[0] * dt, s[1] + v[1] * dt, s[2] + v[2] * dt]);
        Ok((next, v))
    }

    /// Cylinder forces [N] needed to hold the links against gravity (positive = the cylinder
    /// pushes, so retracting it is an overrunning load), by virtual work F_i = τ_i / (dL_i/dθ_i).
    pub fn gravity_forces(&self, s: [f64; 3], payload_kg: f64) -> [f64; 3] {
        let (th, d) = self.angles_and_rates(s);
        self.gravity_at(th, d, payload_kg)
    }

    /// [`Kinematics::gravity_forces`] and [`Kinematics::effective_masses`] from one evaluation of
    /// the joint angles and moment arms (the plant's step needs both).
    pub fn gravity_and_masses(&self, s: [f64; 3], payload_kg: f64) -> ([f64; 3], [f64; 3]) {
        let (th, d) = self.angles_and_rates(s);
        let t12 = th[0] + th[1];
        let dir = [th[0], t12, t12 + th[2]].map(|a| {
            let (sin, cos) = a.sin_cos();
            [cos, sin]
        });
        // Gravity as in `gravity_at`, from the same cosines.
        let [l1, l2, l3] = self.l;
        let x1 = l1 * dir[0][0];
        let x2 = x1 + l2 * dir[1][0];
        let com = [
            self.mass.com[0] * x1,
            x1 + self.mass.com[1] * l2 * dir[1][0],
            x2 + self.mass.com[2] * l3 * dir[2][0],
        ];
        let m = [self.mass.m[0], self.mass.m[1], self.mass.m[2] + payload_kg];
        let joint_x = [0.0, x1, x2];
        let mut f = [0.0; 3];
        for j in 0..3 {
            let tau: f64 = (j..3).map(|k| m[k] * GRAVITY * (com[k] - joint_x[j])).sum();
            f[j] = if d[j].abs() > 1e-9 { tau / d[j] } else { 0.0 };
        }
        (f, self.masses_from(dir, d, payload_kg))
    }

    /// Effective mass [kg] each cylinder drives with the other two held: I_j / (dL_j/dθ_j)²,
    /// where I_j is the moment of inertia about joint j of the links beyond it. Each link is a
    /// slender rod of its length (m·L²/12 about its centre of mass) with its mass at its centre of
    /// mass as in [`Kinematics::gravity_forces`]; the payload is a point mass at the bucket's.
    /// The inertial coupling between the cylinders (off-diagonal mass terms) is left out.
    pub fn effective_masses(&self, s: [f64; 3], payload_kg: f64) -> [f64; 3] {
        let (th, d) = self.angles_and_rates(s);
        let t12 = th[0] + th[1];
        let dir = [th[0], t12, t12 + th[2]].map(|a| [a.cos(), a.sin()]);
        self.masses_from(dir, d, payload_kg)
    }

    /// Joint angles and cylinder moment arms at clamped lengths `s` (the bucket's moment arm
    /// falls back to 1 where the four-bar cannot assemble).
    fn angles_and_rates(&self, s: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let th = self.joint_angles_clamped(s);
        let d = self.cylinder_rates(th).unwrap_or([
            self.tri[0].rate(th[0]),
            self.tri[1].rate(th[1]),
            1.0,
        ]);
        (th, d)
    }

    fn gravity_at(&self, th: [f64; 3], d: [f64; 3], payload_kg: f64) -> [f64; 3] {
        let [l1, l2, l3] = self.l;
        let t12 = th[0] + th[1];
        let t123 = t12 + th[2];
        let x1 = l1 * th[0].cos();
        let x2 = x1 + l2 * t12.cos();
        let com = [
            self.mass.com[0] * x1,
            x1 + self.mass.com[1] * l2 * t12.cos(),
            x2 + self.mass.com[2] * l3 * t123.cos(),
        ];
        let m = [self.mass.m[0], self.mass.m[1], self.mass.m[2] + payload_kg];
        let joint_x = [0.0, x1, x2];
        let mut f = [0.0; 3];
        for j in 0..3 {
            let tau: f64 = (j..3).map(|k| m[k] * GRAVITY * (com[k] - joint_x[j])).sum();
            f[j] = if d[j].abs() > 1e-9 { tau / d[j] } else { 0.0 };
        }
        f
    }

    /// Effective masses from the links' directions (cos, sin of their absolute angles) and
    /// the cylinder moment arms `d`.
    fn masses_from(&self, dir: [[f64; 2]; 3], d: [f64; 3], payload_kg: f64) -> [f64; 3] {
        let mut joint = [[0.0; 2]; 3];
        for j in 1..3 {
            joint[j] = [
                joint[j - 1][0] + self.l[j - 1] * dir[j - 1][0],
                joint[j - 1][1] + self.l[j - 1] * dir[j - 1][1],
            ];
        }
        let com = [0, 1, 2].map(|k| {
            let r = self.mass.com[k] * self.l[k];
            [joint[k][0] + r * dir[k][0], joint[k][1] + r * dir[k][1]]
        });
        let m = [self.mass.m[0], self.mass.m[1], self.mass.m[2] + payload_kg];
        let mut out = [0.0; 3];
        for j in 0..3 {
            let inertia: f64 = (j..3)
                .map(|k| {
                    let r2 = (com[k][0] - joint[j][0]).powi(2) + (com[k][1] - joint[j][1]).powi(2);
                    m[k] * r2 + self.mass.m[k] * self.l[k] * self.l[k] / 12.0
                })
                .sum();
            // A moment arm of zero (toggle) would make the mass infinite; validation keeps the
            // linkage away from it, the floor keeps the division finite regardless.
            out[j] = inertia / d[j].abs().max(1e-3).powi(2);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped machine's kinematics, with its (simulated) link masses.
    fn kin() -> Kinematics {
        let m = crate::SimulatedMachine::default_machine();
        Kinematics::new(&m.description).with_masses(&m.params.masses)
    }

    #[test]
    fn triangle_lengths_match_the_design_ranges() {
        let k = kin();
        // The design ranges: boom 1.53–2.57 m over θ1 −40…55°; arm 1.78–2.96 m over θ2 −150…−40°.
        assert!((k.tri[0].length((-40f64).to_radians()) - 1.534).abs() < 2e-3);
        assert!((k.tri[0].length(55f64.to_radians()) - 2.566).abs() < 2e-3);
        assert!((k.tri[1].length((-150f64).to_radians()) - 2.960).abs() < 2e-3);
        assert!((k.tri[1].length((-40f64).to_radians()) - 1.781).abs() < 2e-3);
    }

    #[test]
    fn bucket_rotation_range() {
        let k = kin();
        let a = k.link.angle(k.link.min).unwrap();
        let b = k.link.angle(k.link.max).unwrap();
        let span = (a - b).abs().to_degrees();
        // Extension curls the bucket (θ3 decreases) over well over 100°.
        assert!(a > b);
        assert!(span > 110.0 && span < 160.0, "span {span}");
    }

    #[test]
    fn rates_match_finite_differences() {
        let k = kin();
        for &t in &[-0.5, 0.0, 0.6] {
            let h = 1e-6;
            let fd = (k.tri[0].length(t + h) - k.tri[0].length(t - h)) / (2.0 * h);
            assert!((fd - k.tri[0].rate(t)).abs() < 1e-7);
        }
        for &t in &[-0.4, 0.3, 1.0] {
            let h = 1e-6;
            let fd = (k.link.length(t + h).unwrap() - k.link.length(t - h).unwrap()) / (2.0 * h);
            assert!(
                (fd - k.link.rate(t).unwrap()).abs() < 1e-6,
                "{fd} vs {:?}",
                k.link.rate(t)
            );
        }
    }

    #[test]
    fn out_of_stroke_and_nan_are_errors() {
        let k = kin();
        assert!(matches!(
            k.forward([1.0, 2.0, 1.6]),
            Err(KinematicsError::OutOfStroke {
                cylinder: "boom",
                ..
            })
        ));
        assert_eq!(
            k.forward([f64::NAN, 2.0, 1.6]),
            Err(KinematicsError::NonFinite)
        );
        assert!(matches!(
            k.inverse(Pose::new(30.0, 0.0, 0.0)),
            Err(KinematicsError::Unreachable { .. })
        ));
    }

    /// m_j = 2·KE / v_j² with KE from finite-difference motion of the link centres of mass and
    /// the links' rotation when only cylinder j moves.
    #[test]
    fn effective_masses_match_kinetic_energy() {
        let k = kin();
        let payload = 120.0;
        let com_and_angles = |s: [f64; 3]| {
            let th = k.joint_angles_clamped(s);
            let abs = [th[0], th[0] + th[1], th[0] + th[1] + th[2]];
            let mut joint = [0.0f64; 2];
            let mut out = [([0.0; 2], 0.0); 3];
            for i in 0..3 {
                let r = k.mass.com[i] * k.l[i];
                out[i] = (
                    [joint[0] + r * abs[i].cos(), joint[1] + r * abs[i].sin()],
                    abs[i],
                );
                joint = [
                    joint[0] + k.l[i] * abs[i].cos(),
                    joint[1] + k.l[i] * abs[i].sin(),
                ];
            }
            out
        };
        for s in [[2.0, 2.3, 1.7], [1.7, 2.8, 1.5], [2.4, 1.9, 2.0]] {
            let m = k.effective_masses(s, payload);
            let (g, m2) = k.gravity_and_masses(s, payload);
            assert_eq!(m, m2);
            let g0 = k.gravity_forces(s, payload);
            for j in 0..3 {
                assert!((g[j] - g0[j]).abs() <= 1e-9 * g0[j].abs().max(1.0));
            }
            for j in 0..3 {
                let d = 1e-6;
                let (mut a, mut b) = (s, s);
                a[j] -= d;
                b[j] += d;
                let (ca, cb) = (com_and_angles(a), com_and_angles(b));
                let mut e2 = 0.0;
                for i in 0..3 {
                    let mass = k.mass.m[i] + if i == 2 { payload } else { 0.0 };
                    let dx = [cb[i].0[0] - ca[i].0[0], cb[i].0[1] - ca[i].0[1]];
                    let rod = k.mass.m[i] * k.l[i] * k.l[i] / 12.0;
                    e2 +=
                        mass * (dx[0] * dx[0] + dx[1] * dx[1]) + rod * (cb[i].1 - ca[i].1).powi(2);
                }
                let expected = e2 / (2.0 * d).powi(2);
                assert!(
                    (m[j] - expected).abs() < 1e-5 * expected,
                    "cylinder {j} at {s:?}: {} vs {expected}",
                    m[j]
                );
            }
        }
    }

    #[test]
    fn gravity_loads_the_boom_in_push() {
        let k = kin();
        let f = k.gravity_forces([2.0, 2.3, 1.7], 0.0);
        // Boom must push to hold the front: tens of kN.
        assert!(f[0] > 2e4 && f[0] < 3e5, "{f:?}");
        let f2 = k.gravity_forces([2.0, 2.3, 1.7], 500.0);
        assert!(f2[0] > f[0]);
    }

    #[test]
    fn dls_is_finite_when_stretched() {
        let k = kin();
        let v = k
            .joint_velocity([0.2, -1e-4, 0.0], [0.1, 0.1, 0.0])
            .unwrap();
        assert!(v.iter().all(|x| x.is_finite() && x.abs() < 100.0), "{v:?}");
    }
}
