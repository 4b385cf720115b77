//! Prints the default leveling reference (cylinder space) and a plant step response.
//!
//! `cargo run -p excavator --example leveling`
#![allow(clippy::needless_range_loop)]
use excavator::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cfg = SimulatedMachine::default_machine();
    let kin = Kinematics::new(&cfg.description);
    let start = kin.inverse(Pose::new(5.5, -0.5, -0.6))?;
    let task = TaskConfig::default_leveling();
    let traj = Trajectory::plan(&task, &kin, start)?;
    println!(
        "# leveling z = -1.6 m, x 6.7 -> 4.0 m at 0.3 m/s; duration {:.1} s",
        traj.duration()
    );
    println!(
        "# peak cylinder speeds boom/arm/bucket {:.3?} m/s",
        traj.peak_speeds()
    );
    println!(
        "{:>6} {:>9} {:>7} {:>7} {:>22} {:>24} {:>24}",
        "t[s]", "phase", "x[m]", "z[m]", "s_R [m]", "v_R [m/s]", "a_R [m/s2]"
    );
    let mut t = 0.0;
    let end = traj
        .tracking_windows()
        .next()
        .map(|w| w.1 + 1.0)
        .unwrap_or(traj.duration());
    while t <= end {
        let r = traj.sample(t);
        println!(
            "{t:6.2} {:>9} {:7.3} {:7.3} [{:6.3} {:6.3} {:6.3}] [{:7.4} {:7.4} {:7.4}] [{:7.4} {:7.4} {:7.4}]",
            format!("{:?}", r.phase),
            r.tcp.x, r.tcp.z, r.s[0], r.s[1], r.s[2], r.v[0], r.v[1], r.v[2], r.a[0], r.a[1], r.a[2]
        );
        t += 0.5;
    }

    println!("\n# step response: boom +60 % at t = 0.1 s (nominal machine), normal vs power mode");
    println!(
        "{:>6} {:>10} {:>10} {:>9} {:>9} {:>10}",
        "t[s]", "v normal", "v power", "dp_n[bar]", "dp_p[bar]", "spool_n"
    );
    let mut pn = Plant::with_seeds(&cfg, Mode::Normal, 0, 0, false)?;
    let mut pp = Plant::with_seeds(&cfg, Mode::Power, 0, 0, false)?;
    for k in 0..=80 {
        let t = k as f64 * 0.01;
        if k == 10 {
            pn.apply([60.0, 0.0, 0.0]);
            pp.apply([60.0, 0.0, 0.0]);
        }
        if k % 4 == 0 {
            let (a, b) = (pn.truth(), pp.truth());
            println!(
                "{t:6.2} {:10.4} {:10.4} {:9.2} {:9.2} {:10.3}",
                a.v[0], b.v[0], a.dp_sys, b.dp_sys, a.spool[0]
            );
        }
        pn.advance(0.01);
        pp.advance(0.01);
    }
    Ok(())
}
