//! Bounded fuzzing of what consumes decoded recordings: the run summary (`xcav report`), the
//! latency table (`xcav latency`), the inverse-model samples and the training data path
//! (`xcav train`, `xcav evaluate`). They live in this binary, so the properties do too (see
//! docs/fuzzing.md). Each case takes a valid synthetic recording and applies one to six
//! structured edits to its decoded messages: a field set to a value its type gets wrong (NaN,
//! ±inf, 1e308, u64::MAX, …, at the offset the contract's own layout names), or a message
//! removed, duplicated or swapped with another (gaps, repeats, ticks out of order).

use proptest::prelude::*;
use proptest::sample::Index;
use shm_types::describe::{Described, Scalar};
use shm_types::{Command, Header, Message, PlantState, PlantTruth, Setpoint, TickDone, Weights};
use shm_types::{N_CYLINDERS, PHASE_APPROACH, PHASE_PAUSE, PHASE_TRACKING};
use testkit::fuzz;
use xcav_recorder::Recording;

use crate::inverse::{signals, Features};

const FILE: &str = "fuzz.mcap";
const TICKS: u64 = 250;

/// A lockstep recording as the stack writes one, with every topic these consumers read:
/// states and truths every tick (a slow sine on every cylinder), setpoints (approach,
/// tracking, pause), commands, acks and a few weights.
fn seed() -> Recording {
    let mut rec = Recording::default();
    let ns = |k: u64| 1_000_000_000 + k * 10_000_000;
    for k in 0..TICKS {
        let h = |dt: u64| Header {
            seq: k,
            tick: k,
            t_origin_ns: ns(k),
            t_pub_ns: ns(k) + dt,
            ..Header::default()
        };
        let t = k as f64 * 0.01;
        let v = |c: usize| 0.05 * (t * (1.0 + c as f64)).sin();
        let s = |c: usize| 2.0 - 0.05 / (1.0 + c as f64) * (t * (1.0 + c as f64)).cos();
        rec.states.push(PlantState {
            header: h(0),
            time_s: t,
            s: [s(0), s(1), s(2)],
            dp_sys: 20.0 + (t * 0.7).sin(),
            ..PlantState::default()
        });
        rec.truths.push(PlantTruth {
            header: h(1_000),
            v: [v(0), v(1), v(2)],
            tcp: [5.0, -1.6 + 0.01 * (t * 2.0).sin(), -0.8],
            dp_sys: 20.0 + (t * 0.7).sin(),
            ..PlantTruth::default()
        });
        let phase = match k {
            0..30 => PHASE_APPROACH,
            30..220 => PHASE_TRACKING,
            _ => PHASE_PAUSE,
        };
        rec.setpoints.push(Setpoint {
            header: h(50_000),
            phase,
            v: [v(0), v(1), v(2)],
            tcp: [5.0, -1.6, -0.8],
            ..Setpoint::default()
        });
        for c in 0..N_CYLINDERS {
            rec.commands[c].push(Command {
                header: h(100_000 + 10_000 * c as u64),
                u: 400.0 * v(c),
                weights_version: k / 100,
                ..Command::default()
            });
            if k % 100 == 99 {
                rec.weights[c].push(Weights {
                    header: h(200_000),
                    version: k / 100 + 1,
                    cylinder: c as u32,
                    n_models: 2,
                    n_params: 4,
                    ..Weights::default()
                });
            }
        }
        rec.acks.push(TickDone {
            header: h(300_000),
            ..TickDone::default()
        });
    }
    rec
}

/// One structured edit of a decoded recording.
#[derive(Debug, Clone)]
enum Edit {
    /// Set element `elem` of field `field` of message `msg` of topic `topic` to the
    /// interesting value `value` of its type.
    Field {
        topic: Index,
        msg: Index,
        field: Index,
        elem: Index,
        value: Index,
    },
    Remove {
        topic: Index,
        msg: Index,
    },
    Duplicate {
        topic: Index,
        msg: Index,
    },
    Swap {
        topic: Index,
        a: Index,
        b: Index,
    },
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let i = any::<Index>;
    let edit = prop_oneof![
        6 => (i(), i(), i(), i(), i()).prop_map(|(topic, msg, field, elem, value)| Edit::Field {
            topic,
            msg,
            field,
            elem,
            value
        }),
        1 => (i(), i()).prop_map(|(topic, msg)| Edit::Remove { topic, msg }),
        1 => (i(), i()).prop_map(|(topic, msg)| Edit::Duplicate { topic, msg }),
        1 => (i(), i(), i()).prop_map(|(topic, a, b)| Edit::Swap { topic, a, b }),
    ];
    proptest::collection::vec(edit, 1..=6)
}

const F64S: [f64; 12] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e308,
    -1e308,
    5e-324,
    1e-9,
    1e9,
    100.0,
    -100.0,
];
const U64S: [u64; 8] = [0, 1, 2, 99, 1 << 53, 1 << 63, u64::MAX - 1, u64::MAX];
const U32S: [u32; 7] = [0, 1, 2, 3, 128, 129, u32::MAX];
const U8S: [u8; 4] = [0, 1, b'x', 255];

/// Writes an interesting value into one field of `msg`, at the offset its layout records.
fn set_field<T: Message>(msg: &mut T, field: &Index, elem: &Index, value: &Index) {
    let f = field.get(T::LAYOUT.fields);
    let (scalar, len, offset) = if f.ty.scalar == Scalar::Header {
        let h = field.get(Header::LAYOUT.fields);
        (h.ty.scalar, h.ty.len, f.offset + h.offset)
    } else {
        (f.ty.scalar, f.ty.len, f.offset)
    };
    let at = offset + elem.index(len.max(1)) * scalar.size();
    let bytes: Vec<u8> = match scalar {
        Scalar::F64 => value.get(&F64S).to_ne_bytes().to_vec(),
        Scalar::U64 => value.get(&U64S).to_ne_bytes().to_vec(),
        Scalar::U32 => value.get(&U32S).to_ne_bytes().to_vec(),
        Scalar::U8 => vec![*value.get(&U8S)],
        Scalar::Header => return,
    };
    assert!(at + bytes.len() <= std::mem::size_of::<T>());
    // SAFETY: `T` is a `repr(C)` wire struct of plain integers and floats (every bit pattern
    // is a value), and `at` is a field's offset from its own layout, inside the struct.
    unsafe {
        let p = (msg as *mut T).cast::<u8>().add(at);
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), p, bytes.len());
    }
}

fn apply_to<T: Message>(msgs: &mut Vec<T>, e: &Edit) {
    if msgs.is_empty() {
        return;
    }
    match e {
        Edit::Field {
            msg,
            field,
            elem,
            value,
            ..
        } => {
            let i = msg.index(msgs.len());
            set_field(&mut msgs[i], field, elem, value);
        }
        Edit::Remove { msg, .. } => {
            msgs.remove(msg.index(msgs.len()));
        }
        Edit::Duplicate { msg, .. } => {
            let i = msg.index(msgs.len());
            msgs.insert(i, msgs[i]);
        }
        Edit::Swap { a, b, .. } => {
            let (a, b) = (a.index(msgs.len()), b.index(msgs.len()));
            msgs.swap(a, b);
        }
    }
}

fn apply(rec: &mut Recording, edits: &[Edit]) {
    for e in edits {
        let (Edit::Field { topic, .. }
        | Edit::Remove { topic, .. }
        | Edit::Duplicate { topic, .. }
        | Edit::Swap { topic, .. }) = e;
        match topic.index(3 + 2 * N_CYLINDERS + 1) {
            0 => apply_to(&mut rec.states, e),
            1 => apply_to(&mut rec.truths, e),
            2 => apply_to(&mut rec.setpoints, e),
            t if t < 3 + N_CYLINDERS => apply_to(&mut rec.commands[t - 3], e),
            t if t < 3 + 2 * N_CYLINDERS => apply_to(&mut rec.weights[t - 3 - N_CYLINDERS], e),
            _ => apply_to(&mut rec.acks, e),
        }
    }
}

/// An error of these paths names the recording, whatever went wrong.
fn check_names_file(e: &anyhow::Error) -> Result<(), TestCaseError> {
    let text = format!("{e:#}");
    prop_assert!(text.contains(FILE), "error does not name {FILE}: {text}");
    Ok(())
}

#[test]
fn the_seed_reaches_every_path() {
    let rec = seed();
    let s = crate::report::Summary::of_recording(&rec, FILE);
    assert!(s
        .height
        .is_some_and(|h| h.rmse_cm.is_finite() && h.samples == 190));
    assert!(s.cylinders.iter().all(|c| c.speed.is_some()));
    let lat = xcav_latency::LatencyReport::of(&rec);
    assert!(lat.rows.iter().any(|r| r.summary.n > 0), "{:?}", lat.rows);
    for f in [
        Features::Truth,
        Features::Smoothed(crate::train::training_windows()),
    ] {
        let (sig, _) = signals(&rec, FILE, f).expect("signals");
        for c in 0..N_CYLINDERS {
            let (train, val, _) =
                crate::train::samples(std::slice::from_ref(&sig), c, 0.004).expect("samples");
            assert!(train.len() + val.len() > 100, "cylinder {c}");
        }
    }
}

proptest! {
    #![proptest_config(fuzz::config())]

    /// The run summary: no panic, and it prints.
    #[test]
    fn report_of_mutated_recordings(e in edits()) {
        let mut rec = seed();
        apply(&mut rec, &e);
        let s = crate::report::Summary::of_recording(&rec, FILE);
        let text = s.to_string();
        prop_assert!(text.contains(FILE));
    }

    /// The latency table: no panic, one histogram per row, ordered quantiles (a miss is a
    /// sample that never arrived, so misses are not bounded by the samples).
    #[test]
    fn latency_of_mutated_recordings(e in edits()) {
        let mut rec = seed();
        apply(&mut rec, &e);
        let lat = xcav_latency::LatencyReport::of(&rec);
        prop_assert_eq!(lat.rows.len(), lat.histograms.len());
        for r in &lat.rows {
            let s = &r.summary;
            let q = [s.p50_ns, s.p90_ns, s.p99_ns, s.p999_ns, s.max_ns];
            prop_assert!(q.windows(2).all(|w| w[0] <= w[1]), "{}: {s:?}", r.hop);
        }
    }

    /// The inverse-model samples and the training data, from true and smoothed features:
    /// an error names the recording; otherwise the dead time is in range and every sample
    /// is finite (the datasets refuse anything else).
    #[test]
    fn training_samples_of_mutated_recordings(e in edits()) {
        let mut rec = seed();
        apply(&mut rec, &e);
        for f in [Features::Truth, Features::Smoothed(crate::train::training_windows())] {
            let sig = match signals(&rec, FILE, f) {
                Ok((sig, dt)) => {
                    prop_assert!(dt.is_finite() && dt > 0.0);
                    sig
                }
                Err(err) => {
                    check_names_file(&err)?;
                    continue;
                }
            };
            for c in 0..N_CYLINDERS {
                match crate::train::samples(std::slice::from_ref(&sig), c, 0.004) {
                    Ok((train, val, delay)) => {
                        prop_assert!(delay <= 30);
                        for d in [&train, &val] {
                            prop_assert!(d.y.iter().all(|y| y.is_finite()));
                            for k in 0..d.len() {
                                prop_assert!(d.row(k).iter().all(|x| x.is_finite()));
                            }
                        }
                    }
                    // `signals` refused every non-finite feature, naming the recording.
                    Err(err) => prop_assert!(false, "cylinder {c}: {err:#}"),
                }
            }
        }
    }
}
