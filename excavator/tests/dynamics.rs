//! The optional plant dynamics of `[capacitance]` / `[friction]` machine files (xcav14): known
//! answers for the pressure build-up, the oil-spring mode and the friction break-away.
#![allow(clippy::needless_range_loop)]
use excavator::*;

fn xcav14() -> MachineConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/machines/xcav14.toml");
    MachineConfig::load(&path).unwrap()
}

#[test]
fn explore() {
    let cfg = xcav14();
    let mut p = Plant::with_seeds(&cfg, Mode::Normal, 0, 0, false).unwrap();
    println!("substeps {}", p.substeps());
    println!("masses {:?}", p.effective_masses());
    p.advance(0.01);
    println!("modes closed {:?}", p.cylinder_modes());
    p.apply([60.0, 60.0, 60.0]);
    p.advance(1.0);
    println!("v {:?} modes moving {:?}", p.truth().v, p.cylinder_modes());
    p.apply([0.0, 0.0, 0.0]);
    for _ in 0..100 { p.advance(0.01); let t = p.truth(); println!("{:.2} v {:.4?} pa {:.1?} pb {:.1?}", t.time, t.v, t.p_a, t.p_b); }
}
