//! Kinematics over the workspace: FK∘IK identity, Jacobians vs finite differences, and the
//! default leveling / sloping tasks inside the strokes.
#![allow(clippy::needless_range_loop)]
use excavator::*;

fn kin() -> Kinematics {
    Kinematics::new(&MachineDescription::default_machine())
}

/// Grid over the full stroke box.
fn grid(k: &Kinematics, n: usize) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    let (b, a, c) = (k.stroke(0), k.stroke(1), k.stroke(2));
    for i in 0..=n {
        for j in 0..=n {
            for l in 0..=n {
                let f = |r: (f64, f64), q: usize| r.0 + (r.1 - r.0) * q as f64 / n as f64;
                out.push([f(b, i), f(a, j), f(c, l)]);
            }
        }
    }
    out
}

#[test]
fn fk_ik_round_trip_over_workspace() {
    let k = kin();
    let mut worst_pose: f64 = 0.0;
    let mut worst_len: f64 = 0.0;
    for s in grid(&k, 12) {
        let p = k.forward(s).unwrap();
        let s2 = k.inverse(p).unwrap();
        let p2 = k.forward(s2).unwrap();
        worst_pose = worst_pose
            .max((p.x - p2.x).abs())
            .max((p.z - p2.z).abs())
            .max((p.phi - p2.phi).abs());
        for i in 0..3 {
            worst_len = worst_len.max((s[i] - s2[i]).abs());
        }
    }
    println!("FK(IK(p)) worst pose error {worst_pose:e}, lengths {worst_len:e}");
    // Measured 6.2e-15 (pose) and 8.9e-16 (lengths): rounding only.
    assert!(worst_pose < 3e-14, "{worst_pose}");
    assert!(worst_len < 5e-15, "{worst_len}");
}

#[test]
fn jacobians_match_finite_differences() {
    let k = kin();
    let h = 1e-6;
    let mut worst_j: f64 = 0.0;
    let mut worst_c: f64 = 0.0;
    for s in grid(&k, 5) {
        let s = k.clamp_strokes([
            s[0].clamp(k.stroke(0).0 + 2e-6, k.stroke(0).1 - 2e-6),
            s[1].clamp(k.stroke(1).0 + 2e-6, k.stroke(1).1 - 2e-6),
            s[2].clamp(k.stroke(2).0 + 2e-6, k.stroke(2).1 - 2e-6),
        ]);
        let th = k.joint_angles(s).unwrap();
        let j = k.joint_jacobian(th);
        let jc = k.cylinder_jacobian(s).unwrap();
        for c in 0..3 {
            let (mut tp, mut tm) = (th, th);
            tp[c] += h;
            tm[c] -= h;
            let (pp, pm) = (k.forward_joints(tp), k.forward_joints(tm));
            let fd = [
                (pp.x - pm.x) / (2.0 * h),
                (pp.z - pm.z) / (2.0 * h),
                (pp.phi - pm.phi) / (2.0 * h),
            ];
            let (mut sp, mut sm) = (s, s);
            sp[c] += h;
            sm[c] -= h;
            let (qp, qm) = (k.forward(sp).unwrap(), k.forward(sm).unwrap());
            let fdc = [
                (qp.x - qm.x) / (2.0 * h),
                (qp.z - qm.z) / (2.0 * h),
                (qp.phi - qm.phi) / (2.0 * h),
            ];
            for r in 0..3 {
                worst_j = worst_j.max((j[(r, c)] - fd[r]).abs());
                worst_c = worst_c.max((jc[(r, c)] - fdc[r]).abs() / (1.0 + fdc[r].abs()));
            }
        }
        // Cylinder velocity inverts the cylinder Jacobian away from the singularity.
        let v = [0.05, -0.08, 0.03];
        let rate = k.pose_rate(s, v).unwrap();
        let v2 = k.cylinder_velocity(s, rate).unwrap();
        for i in 0..3 {
            assert!((v[i] - v2[i]).abs() < 1e-9, "{v:?} vs {v2:?}");
        }
    }
    println!("joint Jacobian worst |J − FD| {worst_j:e}, cylinder Jacobian worst rel {worst_c:e}");
    // Measured 9.5e-10 and 7.7e-10: the finite differences' own error at h = 1e-6.
    assert!(worst_j < 3e-9, "{worst_j}");
    assert!(worst_c < 3e-9, "{worst_c}");
}

fn check_task(task: &TaskConfig) -> Trajectory {
    let k = kin();
    let start = k.inverse(Pose::new(5.5, -0.5, -0.6)).unwrap();
    let traj = Trajectory::plan(task, &k, start).unwrap();
    let mut n = 0;
    let mut max_dev: f64 = 0.0;
    let mut t = 0.0;
    while t <= traj.duration() + 1.0 {
        let r = traj.sample(t);
        k.check_strokes(r.s).unwrap();
        if r.phase == Phase::Tracking {
            n += 1;
            // Reference lengths reproduce the design line through FK.
            let p = k.forward(r.s).unwrap();
            max_dev = max_dev
                .max((p.z - task.surface_z(p.x)).abs())
                .max((p.z - r.tcp.z).abs());
        }
        t += 0.01;
    }
    assert!(n > 500);
    println!("reference TCP off the design line by at most {max_dev:e} m");
    // Measured 5.6e-15 m.
    assert!(max_dev < 3e-14, "{max_dev}");
    traj
}

#[test]
fn default_leveling_is_inside_strokes() {
    let traj = check_task(&TaskConfig::default_leveling());
    let v = traj.peak_speeds();
    println!(
        "leveling duration {:.1} s, peak cylinder speeds {v:.3?} m/s",
        traj.duration()
    );
    // Typical of an 11 t machine levelling at 0.3 m/s: boom ≤ 0.10, arm 0.08–0.12, bucket
    // 0.03–0.11 m/s.
    assert!(
        v[0] < 0.15 && v[1] > 0.06 && v[1] < 0.16 && v[2] < 0.16,
        "{v:?}"
    );
}

#[test]
fn twenty_percent_slope_is_inside_strokes() {
    let traj = check_task(&TaskConfig::default_sloping());
    println!(
        "sloping peak cylinder speeds {:.3?} m/s",
        traj.peak_speeds()
    );
}

#[test]
fn trajectory_velocity_and_acceleration_are_derivatives() {
    let k = kin();
    let start = k.inverse(Pose::new(5.5, -0.5, -0.6)).unwrap();
    let traj = Trajectory::plan(&TaskConfig::default_leveling(), &k, start).unwrap();
    let h = 1e-3;
    let mut worst_v: f64 = 0.0;
    let mut worst_a: f64 = 0.0;
    let mut t = 0.05;
    while t < traj.duration() - 0.05 {
        let (r0, r, r1) = (traj.sample(t - h), traj.sample(t), traj.sample(t + h));
        if r0.phase == r.phase && r1.phase == r.phase {
            for i in 0..3 {
                worst_v = worst_v.max(((r1.s[i] - r0.s[i]) / (2.0 * h) - r.v[i]).abs());
                worst_a = worst_a.max(((r1.v[i] - r0.v[i]) / (2.0 * h) - r.a[i]).abs());
            }
        }
        t += 0.037;
    }
    println!("reference consistency: |ds/dt − v| ≤ {worst_v:e}, |dv/dt − a| ≤ {worst_a:e}");
    // Measured 4.8e-8 and 2.1e-5: the central differences' truncation error at h = 1 ms.
    assert!(worst_v < 2e-7 && worst_a < 1e-4, "{worst_v} {worst_a}");
    let end = traj.sample(traj.duration() + 5.0);
    assert_eq!(end.phase, Phase::Done);
    assert_eq!(end.v, [0.0; 3]);
}

#[test]
fn differential_ik_follows_a_line() {
    let k = kin();
    let mut s = k.inverse(Pose::new(6.7, -1.6, -0.78)).unwrap();
    let dt = 0.01;
    let mut worst: f64 = 0.0;
    for n in 0..900 {
        let t = n as f64 * dt;
        let target = Pose::new(6.7 - 0.3 * t, -1.6, -0.78);
        let (next, _) = k
            .differential_ik_step(s, target, [-0.3, 0.0, 0.0], 2.0, [0.3; 3], dt)
            .unwrap();
        s = next;
        let p = k.forward(s).unwrap();
        worst = worst.max((p.z + 1.6).abs());
    }
    println!("differential IK height deviation {worst:e} m");
    assert!(worst < 1e-3);
}
