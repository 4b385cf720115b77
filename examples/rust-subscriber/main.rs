//! Joins a running xcav stack and prints every plant state as one JSON line, with the project's
//! own client library (`xcav_runtime` over iceoryx2, `shm_types` for the contract).
//!
//! `cargo run --release --bin xcav-example-subscriber -- DOMAIN [COUNT]`

use std::time::Duration;

use shm_types::{PlantState, PLANT_STATE};
use xcav_runtime::{Domain, Runtime, ServiceQos};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let domain = args.next().ok_or("usage: rust-subscriber DOMAIN [COUNT]")?;
    let count: u64 = args.next().map_or(Ok(u64::MAX), |c| c.parse())?;
    // The runtime opens (or creates) the service with the contract's settings, so this works
    // whether the stack starts before or after it; Ctrl-C ends it.
    let rt = Runtime::new(&Domain::new(&domain)?, "rust-subscriber")?;
    let mut states = rt.subscriber::<PlantState>(PLANT_STATE, ServiceQos::SINGLE, 256)?;
    let mut printed = 0;
    while printed < count {
        // Sleeps on the event service; gives up after 10 s without a state.
        let Some(s) = states.recv_timeout(Duration::from_secs(10))? else {
            break;
        };
        let line = serde_json::json!({
            "tick": s.header.tick, "time_s": s.time_s, "s": s.s, "dp_sys": s.dp_sys,
            "faults": s.faults,
        });
        println!("{line}");
        printed += 1;
    }
    if printed == 0 {
        return Err(format!("no plant state in domain {domain} within 10 s").into());
    }
    Ok(())
}
