//! The envelope's tick path allocates nothing (counting global allocator).

use shm_types::{Header, Operator};

use xcav_envelope::Envelope;

#[global_allocator]
static ALLOC: testkit::CountingAllocator = testkit::CountingAllocator;

#[test]
fn applying_the_envelope_does_not_allocate() {
    let mut m = excavator::MachineDescription::default_machine();
    // Limits and a workspace that act, so every branch runs.
    m.limits.command_max_percent = 40.0;
    m.limits.slew_max_percent_per_s = 200.0;
    m.limits.ramp_in_s = 0.5;
    m.workspace.ground_z_m = -2.0;
    let mut env = Envelope::new(&m, 0.01, Some(0.2)).with_margin(0.05);
    let kin = excavator::Kinematics::new(&m);
    let below = kin.inverse(excavator::Pose::new(5.5, -2.2, -0.8)).unwrap();
    let inside = kin.inverse(excavator::Pose::new(5.5, -1.6, -0.8)).unwrap();
    let mut flags = 0;
    let (_, n) = testkit::count_allocations(|| {
        for k in 0..500u64 {
            let now = k * 10_000_000;
            if k % 5 == 0 && k < 300 {
                let op = Operator {
                    header: Header {
                        seq: k,
                        ..Header::default()
                    },
                    enable: 1,
                    estop: u32::from(k == 250),
                };
                env.offer_operator(&op, now);
            }
            let s = if k % 2 == 0 { below } else { inside };
            for i in 0..3 {
                let u = 80.0 * ((k as f64) * 0.1 + i as f64).sin();
                flags |= env.apply(i, s, u, now).1;
            }
        }
    });
    assert_eq!(n, 0, "the envelope allocated {n} times");
    // The branches ran: the limit, the slew, the ramp, the ground and the e-stop acted.
    use shm_types::{
        ENVELOPE_COMMAND_LIMIT, ENVELOPE_ESTOP, ENVELOPE_GROUND, ENVELOPE_RAMP, ENVELOPE_SLEW,
    };
    let all =
        ENVELOPE_COMMAND_LIMIT | ENVELOPE_SLEW | ENVELOPE_RAMP | ENVELOPE_GROUND | ENVELOPE_ESTOP;
    assert_eq!(flags & all, all, "{flags:#b}");
}
