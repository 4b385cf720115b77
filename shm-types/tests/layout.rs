//! Pins the byte layout of every message independently of the generated documents, and checks
//! the contract's description of itself against the compiler's layout.

use std::mem::size_of;

use shm_types::generate::layouts;
use shm_types::*;

#[test]
fn sizes_are_pinned() {
    const H: usize = 40;
    assert_eq!(size_of::<Header>(), H);
    assert_eq!(
        size_of::<PlantState>(),
        H + 9 * 8 + 4 * 8 + 6 * 8 + 2 * 8 + 2 * 8 + 8
    );
    assert_eq!(size_of::<PlantTruth>(), H + 12 * 8 + 2 * 8 + 8);
    assert_eq!(size_of::<Setpoint>(), H + 18 * 8 + 8 + 8);
    // … saturated, input_faults | envelope, reserved.
    assert_eq!(size_of::<Command>(), H + 7 * 8 + 8 + 8 + 8 + 8 + 8);
    assert_eq!(size_of::<Weights>(), H + 3 * 8 + 16 + 512 * 8);
    assert_eq!(size_of::<TickDone>(), H + 32 + 8);
    assert_eq!(size_of::<Status>(), H + 32 + 8 * 4 + 8);
    assert_eq!(size_of::<RunControl>(), H + 8);
    assert_eq!(size_of::<Operator>(), H + 8);
}

#[test]
fn type_names_carry_the_contract_version_and_reach_iceoryx2() {
    use iceoryx2::prelude::ZeroCopySend;
    let prefix = format!("xcav.v{CONTRACT_VERSION}.");
    for l in layouts().iter().skip(1) {
        let t = l.type_name.expect("a message has a type name");
        assert_eq!(t, format!("{prefix}{}", l.name));
    }
    // What iceoryx2 compares when a service is opened.
    assert_eq!(
        unsafe { <PlantState as ZeroCopySend>::type_name() },
        PlantState::TYPE_NAME
    );
    assert_eq!(
        unsafe { <Weights as ZeroCopySend>::type_name() },
        format!("xcav.v{CONTRACT_VERSION}.Weights")
    );
}

#[test]
fn fields_are_contiguous_without_hidden_padding() {
    for l in layouts() {
        let mut next = 0;
        for f in l.fields {
            assert_eq!(
                f.offset, next,
                "{}.{} does not follow the previous field",
                l.name, f.name
            );
            next = f.offset + f.ty.size();
        }
        assert_eq!(next, l.size, "{} has trailing padding", l.name);
        assert!(
            l.fields.iter().all(|f| !f.doc.trim().is_empty()),
            "{}: a field without docs",
            l.name
        );
    }
}

#[test]
fn json_views_serialize() {
    let mut w = Weights {
        n_models: 2,
        n_params: 3,
        ..Weights::default()
    };
    w.w[5] = 1.5;
    let json = serde_json::to_value(w).expect("weights serialize");
    assert_eq!(json["w"].as_array().map(|a| a.len()), Some(6));
    let status = Status {
        role: Name32::new("plant"),
        ..Status::default()
    };
    assert_eq!(
        serde_json::to_value(status).expect("status serializes")["role"],
        "plant"
    );
}

#[test]
fn json_round_trips() {
    let mut w = Weights {
        n_models: 2,
        n_params: 3,
        version: 7,
        ..Weights::default()
    };
    w.w[4] = -2.5;
    let back: Weights = serde_json::from_str(&serde_json::to_string(&w).expect("ser")).expect("de");
    assert_eq!(back, w);
    let bad = r#"{"header":{"seq":0,"tick":0,"t_origin_ns":0,"t_recv_ns":0,"t_pub_ns":0},"version":1,"fingerprint":1,"updates":0,"cylinder":0,"n_models":2,"n_params":3,"w":[1.0]}"#;
    assert!(serde_json::from_str::<Weights>(bad).is_err());
    let st = PlantState {
        s: [1.0, 2.0, 3.0],
        ..PlantState::default()
    };
    let back: PlantState =
        serde_json::from_str(&serde_json::to_string(&st).expect("ser")).expect("de");
    assert_eq!(back, st);
}
