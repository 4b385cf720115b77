//! The plant driven the way both speed measurements drive it (`benches/plant.rs`,
//! `examples/plant_speed.rs`): full-deflection APRBS on all three cylinders through the
//! workspace guard, a command and a sensor sample every 10 ms tick.

use excavator::*;

/// A plant with its excitation and guard.
pub struct Drive {
    /// The plant.
    pub plant: Plant,
    exc: Excitation,
    guard: WorkspaceGuard,
    t: f64,
}

impl Drive {
    /// The plant of `cfg` (normal mode, seed 1) with its APRBS.
    pub fn new(cfg: &SimulatedMachine) -> Result<Self, Box<dyn std::error::Error>> {
        let plant = Plant::new(cfg, Mode::Normal, 1)?;
        let exc = Excitation::new(
            &ExcitationConfig::Aprbs {
                hold_min: 0.2,
                hold_max: 1.5,
                amplitude: 100.0,
                cylinders: vec![0, 1, 2],
                zero_probability: 0.0,
            },
            1,
            0.01,
        )?;
        let guard = WorkspaceGuard::new(plant.kinematics(), 0.1);
        Ok(Drive {
            plant,
            exc,
            guard,
            t: 0.0,
        })
    }

    /// One 10 ms tick: sample, command, advance.
    pub fn tick(&mut self) {
        let m = self.plant.measure();
        let u = self.guard.filter(m.s, self.exc.sample(self.t));
        self.plant.apply(u);
        self.plant.advance(0.01);
        self.t += 0.01;
    }
}
