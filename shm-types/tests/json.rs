//! Every `f64` field of every message survives JSON with a non-finite value: a recording that
//! carries one bad sensor value stays readable (by our reader, and by schema-checking tools).

use shm_types::describe::Scalar;
use shm_types::*;

struct NonFiniteRoundTrip(f64);

impl ForMessage for NonFiniteRoundTrip {
    type Output = ();
    fn run<T: Message>(self) {
        let mut m = T::default();
        let layout = T::LAYOUT;
        let base = &mut m as *mut T as *mut u8;
        let mut floats = Vec::new();
        for f in layout.fields.iter().filter(|f| f.ty.scalar == Scalar::F64) {
            for i in 0..f.ty.len {
                let off = f.offset + 8 * i;
                // SAFETY: the layout's offsets are `offset_of!` of f64 fields inside `m`.
                unsafe { base.add(off).cast::<f64>().write_unaligned(self.0) };
                // Only the used weights are written (one model of one parameter, below);
                // the others read back as 0.
                let unused = layout.name == "Weights" && i > 0;
                floats.push((off, if unused { 0.0 } else { self.0 }));
            }
        }
        if let Some(w) = (&mut m as &mut dyn std::any::Any).downcast_mut::<Weights>() {
            // Only the used weights are written; use one model of one parameter.
            (w.n_models, w.n_params) = (1, 1);
        }
        let json = serde_json::to_string(&m).unwrap();
        assert!(!json.contains("null"), "{}: {json}", layout.name);
        let back: T = serde_json::from_str(&json)
            .unwrap_or_else(|e| panic!("{} does not read back: {e}\n{json}", layout.name));
        let back_base = &back as *const T as *const u8;
        for (off, expected) in floats {
            // SAFETY: as above.
            let v = unsafe { back_base.add(off).cast::<f64>().read_unaligned() };
            assert!(
                v.to_bits() == expected.to_bits() || (v.is_nan() && expected.is_nan()),
                "{} at offset {off}: {v} read back, {expected} written",
                layout.name
            );
        }
        let schema = shm_types::json::strict_schema::<T>();
        let text = schema.to_string();
        if layout.fields.iter().any(|f| f.ty.scalar == Scalar::F64) {
            assert!(text.contains("Infinity"), "{}: {text}", layout.name);
        }
    }
}

#[test]
fn every_float_field_writes_and_reads_non_finite_values() {
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300] {
        for name in shm_types::generate::layouts()
            .iter()
            .filter_map(|l| l.type_name)
        {
            for_message(name, NonFiniteRoundTrip(v)).expect("a contract message");
        }
    }
}
