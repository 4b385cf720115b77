//! Optional cylinder dynamics of a machine file with `[capacitance]` (and `[friction]`): the two
//! chamber pressures are states, filled by oil of bulk modulus β, and the cylinder is a mass
//! between two oil springs, pushed by p_A·A_A − p_B·A_B against its load and friction.
//!
//! Per cylinder, SI units (Pa, m³/s, N, kg), with V_A = V_hose,A + A_A·(s − s_min) and
//! V_B = V_hose,B + A_B·(s_max − s):
//!
//! ```text
//! dp_A/dt = β/V_A · (Q_A − A_A·v)        Q = compensated meter-in flow on the inlet side,
//! dp_B/dt = β/V_B · (Q_B + A_B·v)            −g·√(p − p_T) through the outlet orifice
//! m·dv/dt = p_A·A_A − p_B·A_B − F_load − F_friction(v)
//! ```
//!
//! Make-up (anti-cavitation) valves keep each chamber at or above the tank back pressure p_T,
//! port reliefs at or below the relief pressure. Integration per step of dt: the pressures
//! first (the outlet orifice implicitly, in closed form, so an orifice near Δp = 0 cannot make
//! it unstable), then the velocity from the new pressures (semi-implicit Euler: the oil-spring
//! mode neither grows nor decays numerically for ω·dt < 2), then the position.

use crate::hydraulics::BAR;
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// Orifice reference pressure drop: `meter_out_lpm` is the flow at full opening and 100 bar.
const ORIFICE_REF_PA: f64 = 100.0 * BAR;

/// Friction of one cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FrictionParams {
    /// Coulomb force F_C [N].
    pub coulomb: f64,
    /// Break-away force F_S ≥ F_C [N].
    pub stiction: f64,
    /// Viscous coefficient b [N·s/m].
    pub viscous: f64,
    /// Stribeck velocity v_S [m/s].
    pub stribeck: f64,
}

impl FrictionParams {
    /// Friction force [N] while sliding at `v` ≠ 0, opposing it (the sign of `v`):
    /// F_C + (F_S − F_C)·exp(−(v/v_S)²) + b·|v|.
    pub fn sliding(&self, v: f64) -> f64 {
        let m = v.abs();
        // Beyond 6 v_S the Stribeck term is below 2.4e-16 of its peak: skip the exp.
        let stribeck = if self.stiction > self.coulomb && m < 6.0 * self.stribeck {
            (self.stiction - self.coulomb) * (-(m / self.stribeck).powi(2)).exp()
        } else {
            0.0
        };
        v.signum() * (self.coulomb + stribeck + self.viscous * m)
    }

    /// Whether a cylinder at rest sticks (any dry friction).
    pub fn sticks(&self) -> bool {
        self.stiction > 0.0
    }
}

/// Constants of one compressible cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CylinderDynamics {
    /// Effective bulk modulus β [Pa].
    pub bulk_modulus: f64,
    /// Piston-side area A_A [m²].
    pub area_a: f64,
    /// Rod-side area A_B [m²].
    pub area_b: f64,
    /// Unswept piston-side volume V_hose,A [m³].
    pub hose_a: f64,
    /// Unswept rod-side volume V_hose,B [m³].
    pub hose_b: f64,
    /// Stroke (min, max) [m].
    pub stroke: (f64, f64),
    /// Tank back pressure p_T, the floor of both chambers [Pa].
    pub p_tank: f64,
    /// Port relief, the ceiling of both chambers [Pa].
    pub p_relief: f64,
    /// Friction (all zero: none).
    pub friction: FrictionParams,
}

/// State of one compressible cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CylinderState {
    /// Length [m].
    pub s: f64,
    /// Velocity [m/s].
    pub v: f64,
    /// Acceleration of the last step [m/s²].
    pub a: f64,
    /// Piston-side pressure [Pa].
    pub p_a: f64,
    /// Rod-side pressure [Pa].
    pub p_b: f64,
}

/// What drives one cylinder during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Spool direction: +1 extends (A is the inlet), −1 retracts, 0 closed.
    pub dir: f64,
    /// Compensated meter-in flow into the inlet chamber [m³/s] (≥ 0).
    pub q_in: f64,
    /// Outlet orifice coefficient g [m³/s per √Pa]: Q = g·√(p − p_T).
    pub g_out: f64,
    /// Load force the cylinder holds [N] (positive = it must push).
    pub force: f64,
    /// Effective mass [kg].
    pub mass: f64,
}

impl Drive {
    /// Outlet orifice coefficient for a section passing `k_out` [m³/s] at full opening and
    /// 100 bar, at metering opening `open` (0..1).
    pub fn orifice(k_out: f64, open: f64) -> f64 {
        k_out * open / ORIFICE_REF_PA.sqrt()
    }
}

/// A lightly damped mode: natural frequency and damping ratio.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Oscillation {
    /// Undamped natural frequency ω_n / 2π [Hz].
    pub frequency_hz: f64,
    /// Damping ratio ζ.
    pub damping: f64,
}

impl CylinderDynamics {
    /// Chamber volumes (V_A, V_B) [m³] at length `s`.
    pub fn volumes(&self, s: f64) -> (f64, f64) {
        let (lo, hi) = self.stroke;
        (
            self.hose_a + self.area_a * (s - lo).max(0.0),
            self.hose_b + self.area_b * (hi - s).max(0.0),
        )
    }

    /// Oil-spring stiffness k = β·(A_A²/V_A + A_B²/V_B) [N/m] with both chambers closed.
    pub fn stiffness(&self, s: f64) -> f64 {
        let (va, vb) = self.volumes(s);
        self.bulk_modulus * (self.area_a * self.area_a / va + self.area_b * self.area_b / vb)
    }

    /// Static chamber pressures [Pa] holding `force` [N] at rest, the low side at the tank.
    pub fn rest_pressures(&self, force: f64) -> (f64, f64) {
        let (pa, pb) = crate::hydraulics::chamber_pressures(
            force,
            self.area_a,
            self.area_b,
            self.p_tank / BAR,
        );
        ((pa * BAR).min(self.p_relief), (pb * BAR).min(self.p_relief))
    }

    /// One chamber over dt: p' = β/V·(q_other − g·√(p' − p_T)), implicit in the orifice
    /// term (a quadratic in √(p' − p_T)), then held between the tank and the relief.
    fn chamber(&self, p: f64, volume: f64, q_other: f64, g: f64, dt: f64) -> f64 {
        let r = self.bulk_modulus / volume * dt;
        let c = p - self.p_tank + r * q_other;
        let y = if g > 0.0 && c > 0.0 {
            // z² + b·z − c = 0, positive root in the form without cancellation.
            let b = r * g;
            let z = 2.0 * c / (b + (b * b + 4.0 * c).sqrt());
            z * z
        } else {
            c
        };
        self.p_tank + y.clamp(0.0, self.p_relief - self.p_tank)
    }

    /// One step of `dt` seconds.
    pub fn step(&self, st: &mut CylinderState, d: &Drive, dt: f64) {
        let (va, vb) = self.volumes(st.s);
        let (qa, ga, qb, gb) = if d.dir > 0.0 {
            (d.q_in, 0.0, 0.0, d.g_out)
        } else if d.dir < 0.0 {
            (0.0, d.g_out, d.q_in, 0.0)
        } else {
            (0.0, 0.0, 0.0, 0.0)
        };
        st.p_a = self.chamber(st.p_a, va, qa - self.area_a * st.v, ga, dt);
        st.p_b = self.chamber(st.p_b, vb, qb + self.area_b * st.v, gb, dt);

        let f_net = st.p_a * self.area_a - st.p_b * self.area_b - d.force;
        let fr = &self.friction;
        let v0 = st.v;
        if v0 == 0.0 && fr.sticks() && f_net.abs() <= fr.stiction {
            // Stuck: friction takes whatever the oil pushes, up to the break-away force.
            st.a = 0.0;
        } else {
            let f_fric = if v0 == 0.0 {
                f_net.signum() * fr.stiction
            } else {
                fr.sliding(v0)
            };
            let acc = (f_net - f_fric) / d.mass;
            let v1 = v0 + acc * dt;
            // Dry friction cannot reverse the motion within a step: the cylinder stops, and the
            // next step decides whether it breaks away again.
            st.v = if fr.sticks() && v1 * v0 < 0.0 {
                0.0
            } else {
                v1
            };
            st.a = (st.v - v0) / dt;
        }
        st.s += st.v * dt;
        let (lo, hi) = self.stroke;
        if st.s >= hi {
            st.s = hi;
            if st.v > 0.0 {
                st.v = 0.0;
                st.a = 0.0;
            }
        } else if st.s <= lo {
            st.s = lo;
            if st.v < 0.0 {
                st.v = 0.0;
                st.a = 0.0;
            }
        }
    }

    /// The oil-spring mode linearised at state `st` under drive `d` (compensated inlet flow as
    /// an ideal source, outlet orifice conductance g/(2√(p − p_T)), a chamber at the tank
    /// pressure held there by its make-up valve, viscous and Stribeck slope of the friction;
    /// Coulomb friction is a constant there). `None` if it is not oscillatory.
    pub fn mode(&self, st: &CylinderState, d: &Drive) -> Option<Oscillation> {
        let (va, vb) = self.volumes(st.s);
        let (ra, rb) = (self.bulk_modulus / va, self.bulk_modulus / vb);
        // Conductance of the outlet orifice, finite even at Δp → 0 (1 Pa floor).
        let cond = |p: f64| d.g_out / (2.0 * (p - self.p_tank).max(1.0).sqrt());
        let (ca, cb) = if d.dir > 0.0 {
            (0.0, cond(st.p_b))
        } else if d.dir < 0.0 {
            (cond(st.p_a), 0.0)
        } else {
            (0.0, 0.0)
        };
        // A chamber held at the tank by its make-up valve (an overrunning load draws more than
        // its inlet delivers) has no spring: pin its pressure (a pole far beyond the mode).
        let (qa, qb) = if d.dir > 0.0 {
            (d.q_in, 0.0)
        } else if d.dir < 0.0 {
            (0.0, d.q_in)
        } else {
            (0.0, 0.0)
        };
        let pinned_a = st.p_a <= self.p_tank && qa - self.area_a * st.v < 0.0;
        let pinned_b = st.p_b <= self.p_tank && qb + self.area_b * st.v < 0.0;
        let fr = &self.friction;
        let h = 1e-6;
        let slope = if st.v != 0.0 {
            (fr.sliding(st.v + h) - fr.sliding(st.v - h)) / (2.0 * h)
        } else {
            fr.viscous
        };
        let m = d.mass;
        // Pressures in units of σ Pa balance the matrix (raw, its entries span 16 decades and
        // the eigenvalues lose digits).
        let sigma = (ra.max(rb) * m).sqrt();
        let row = |pinned: bool, r: f64, c: f64, a: f64| {
            if pinned {
                (-1e9, 0.0)
            } else {
                (-r * c, r * a / sigma)
            }
        };
        let (jaa, jav) = row(pinned_a, ra, ca, -self.area_a);
        let (jbb, jbv) = row(pinned_b, rb, cb, self.area_b);
        let jac = Matrix3::new(
            jaa,
            0.0,
            jav,
            0.0,
            jbb,
            jbv,
            self.area_a * sigma / m,
            -self.area_b * sigma / m,
            -slope / m,
        );
        let lambda = jac
            .complex_eigenvalues()
            .iter()
            .copied()
            .find(|l| l.im > 1e-9)?;
        let wn = lambda.norm();
        Some(Oscillation {
            frequency_hz: wn / (2.0 * std::f64::consts::PI),
            damping: -lambda.re / wn,
        })
    }

    /// Steady speed [m/s] in direction `dir` (±1) under meter-in flow `flow(p_in)` [m³/s] as a
    /// function of the inlet pressure [Pa], outlet orifice `g_out` and load `force` [N] — where
    /// [`CylinderDynamics::step`] settles. The faster of two equilibria wins: meter-in
    /// (v = Q/A_in, the inlet pressure carrying load, friction and the outlet back pressure) and
    /// meter-out (an overrunning load, the inlet at the tank through the make-up valve, the speed
    /// set by the outlet orifice).
    pub fn steady_speed(&self, dir: f64, flow: impl Fn(f64) -> f64, g_out: f64, force: f64) -> f64 {
        if dir == 0.0 || g_out <= 0.0 {
            return 0.0;
        }
        let (a_in, a_out) = if dir > 0.0 {
            (self.area_a, self.area_b)
        } else {
            (self.area_b, self.area_a)
        };
        let load = dir * force;
        let fr = |v: f64| self.friction.sliding(v.max(1e-12));
        let p_out = |v: f64| self.p_tank + (a_out * v / g_out).powi(2);
        let p_in = |v: f64| (load + fr(v) + p_out(v) * a_out) / a_in;
        // Meter-in: v = Q(p_in(v))/A_in; Q falls as p_in rises, so one root in [0, Q(0)/A_in].
        let v_in = bisect(0.0, flow(p_in(0.0)) / a_in, |v| v - flow(p_in(v)) / a_in);
        // Meter-out: the inlet at p_T, the force balance sets the outlet pressure.
        let p_out_fb = |v: f64| (self.p_tank * a_in - load - fr(v)) / a_out;
        let orifice_v = |v: f64| g_out * (p_out_fb(v) - self.p_tank).max(0.0).sqrt() / a_out;
        let v_out = if orifice_v(0.0) > 0.0 {
            bisect(0.0, orifice_v(0.0) + 1.0, |v| v - orifice_v(v))
        } else {
            0.0
        };
        dir * v_in.max(v_out)
    }
}

/// Root of an increasing `f` on [lo, hi] by bisection to machine precision (f(lo) ≥ 0: lo).
fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    if f(lo) >= 0.0 {
        return lo;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boom() -> CylinderDynamics {
        CylinderDynamics {
            bulk_modulus: 9000.0 * BAR,
            area_a: 0.0157,
            area_b: 0.0080,
            hose_a: 3e-3,
            hose_b: 3e-3,
            stroke: (1.54, 2.56),
            p_tank: 5.0 * BAR,
            p_relief: 280.0 * BAR,
            friction: FrictionParams::default(),
        }
    }

    #[test]
    fn sliding_friction_falls_from_stiction_to_coulomb() {
        let f = FrictionParams {
            coulomb: 1000.0,
            stiction: 1500.0,
            viscous: 2e4,
            stribeck: 0.005,
        };
        assert!((f.sliding(1e-9) - 1500.0).abs() < 1e-3);
        assert!((f.sliding(-0.1) + 1000.0 + 2e3).abs() < 1e-6);
        assert!(f.sliding(0.004) < f.sliding(0.001));
    }

    #[test]
    fn closed_chambers_are_an_undamped_spring() {
        let c = boom();
        let st = CylinderState {
            s: 2.0,
            ..Default::default()
        };
        let d = Drive {
            dir: 0.0,
            q_in: 0.0,
            g_out: 0.0,
            force: 0.0,
            mass: 1e5,
        };
        let m = c.mode(&st, &d).unwrap();
        let wn = (c.stiffness(2.0) / 1e5).sqrt();
        let err = (m.frequency_hz * 2.0 * std::f64::consts::PI - wn).abs() / wn;
        assert!(err < 1e-9, "relative error {err}");
        assert!(m.damping.abs() < 1e-12, "{}", m.damping);
    }

    #[test]
    fn implicit_orifice_drains_a_chamber_without_overshoot() {
        let c = boom();
        // A huge orifice on a small volume: explicit Euler would overshoot below the tank.
        let mut p = 200.0 * BAR;
        for _ in 0..100 {
            let next = c.chamber(p, 1e-4, 0.0, 1e-3, 1e-3);
            assert!(next <= p && next >= c.p_tank);
            p = next;
        }
        assert!(p - c.p_tank < 1.0, "{p}");
    }
}
