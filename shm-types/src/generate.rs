//! Documents and clients generated from the contract's own description ([`crate::describe`],
//! [`crate::qos`]): the generated sections of `CONTRACT.md`, the C header and the Python module.
//! `tests/generated.rs` compares them with the committed files (`UPDATE_CONTRACT=1` rewrites
//! them).

use std::fmt::Write;

use crate::describe::{Constant, Described, FieldType, Layout, Scalar};
use crate::qos::{services, ServiceQos, EVENT_QOS, PUBLISHER_MAX_LOANED_SAMPLES};
use crate::*;

/// The header and every message, in contract order.
pub fn layouts() -> [Layout; 10] {
    [
        Header::LAYOUT,
        PlantState::LAYOUT,
        PlantTruth::LAYOUT,
        Setpoint::LAYOUT,
        Command::LAYOUT,
        Weights::LAYOUT,
        TickDone::LAYOUT,
        Status::LAYOUT,
        RunControl::LAYOUT,
        Operator::LAYOUT,
    ]
}

/// Every group of constants: a title and its table.
pub fn constant_groups() -> [(&'static str, &'static [Constant]); 11] {
    [
        ("Limits and markers", LIMITS),
        ("`PlantState::faults` bits", FAULT_BITS),
        ("`PlantState::mode`", MODES),
        ("`Setpoint::phase`", PHASES),
        ("`Command::input_faults` bits", INPUT_BITS),
        ("`Command::envelope` bits", ENVELOPE_BITS),
        ("`Status::state`", STATES),
        ("`Status::wait`", WAITS),
        ("`Status::sched_policy`", SCHED_POLICIES),
        ("`Status::rt_granted` / `rt_refused` bits", RT_BITS),
        ("`RunControl::command`", RUN_COMMANDS),
    ]
}

/// The first line of a rustdoc text, without the markdown of links.
fn summary(doc: &str) -> String {
    doc.lines()
        .map(str::trim)
        .take_while(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
        .replace('|', "\\|")
}

fn hex_or_dec(c: &Constant) -> String {
    if c.value == u64::MAX {
        "`u64::MAX` (18446744073709551615)".into()
    } else {
        c.value.to_string()
    }
}

/// A setting's value.
enum Setting {
    Count(usize),
    Flag(bool),
}

impl Setting {
    fn md(&self) -> String {
        match self {
            Setting::Count(n) => n.to_string(),
            Setting::Flag(b) => b.to_string(),
        }
    }
    fn py(&self) -> String {
        match self {
            Setting::Count(n) => n.to_string(),
            Setting::Flag(true) => "True".into(),
            Setting::Flag(false) => "False".into(),
        }
    }
}

/// The publish-subscribe settings every service shares, by their iceoryx2 builder names
/// (`max_publishers`, `history_size` and `subscriber_max_buffer_size` are per service).
fn pubsub_settings() -> [(&'static str, Setting); 4] {
    let q = ServiceQos::SINGLE;
    [
        ("max_subscribers", Setting::Count(q.max_subscribers)),
        ("max_nodes", Setting::Count(q.max_nodes)),
        (
            "subscriber_max_borrowed_samples",
            Setting::Count(q.subscriber_max_borrowed_samples),
        ),
        ("enable_safe_overflow", Setting::Flag(q.safe_overflow)),
    ]
}

/// The settings of every event service.
fn event_settings() -> [(&'static str, usize); 3] {
    [
        ("max_notifiers", EVENT_QOS.max_notifiers),
        ("max_listeners", EVENT_QOS.max_listeners),
        ("max_nodes", EVENT_QOS.max_nodes),
    ]
}

/// `CONTRACT.md`'s services section: names, payloads and every service setting.
pub fn services_md() -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| service | payload `type_name` | size | publishers | `max_publishers` | `history_size` | `subscriber_max_buffer_size` | actuating | notes |"
    );
    let _ = writeln!(
        s,
        "| --- | --- | ---: | --- | ---: | ---: | ---: | --- | --- |"
    );
    for x in services() {
        let _ = writeln!(
            s,
            "| `{}` | `{}` | {} | {} | {} | {} | {} | {} | {} |",
            x.name,
            x.payload,
            x.payload_size,
            x.publishers,
            x.qos.max_publishers,
            x.qos.history_size,
            x.qos.subscriber_max_buffer_size,
            if x.actuating { "yes" } else { "no" },
            x.notes
        );
    }
    let _ = writeln!(
        s,
        "\n*Actuating*: what arrives on it can move the machine. A bridge to another host \
         (`xcav-bridge`) imports such a topic only when its configuration names it under \
         `import_actuating`; the others may be imported under `import`.\n"
    );
    let _ = writeln!(
        s,
        "Every publish-subscribe service is created with these settings (iceoryx2 \
         `service_builder(name).publish_subscribe::<T>()`); `max_publishers`, `history_size` and \
         `subscriber_max_buffer_size` are per service, as listed above:\n"
    );
    let _ = writeln!(s, "| setting | value |\n| --- | ---: |");
    for (k, v) in pubsub_settings() {
        let _ = writeln!(s, "| `{k}` | {} |", v.md());
    }
    let _ = writeln!(
        s,
        "\nEvery data service `S` has an event service `S{EVENT_SUFFIX}` (iceoryx2 \
         `service_builder(name).event()`), created with:\n"
    );
    let _ = writeln!(s, "| setting | value |\n| --- | ---: |");
    for (k, v) in event_settings() {
        let _ = writeln!(s, "| `{k}` | {v} |");
    }
    let _ = writeln!(
        s,
        "\nOther settings are iceoryx2 0.10's defaults. xcav's own publishers use \
         `max_loaned_samples({PUBLISHER_MAX_LOANED_SAMPLES})` and discard data when a \
         subscriber is full (port settings, free for a foreign client)."
    );
    s
}

/// `CONTRACT.md`'s constants section.
pub fn constants_md() -> String {
    let mut s = String::new();
    for (title, group) in constant_groups() {
        let _ = writeln!(
            s,
            "### {title}\n\n| name | type | value | meaning |\n| --- | --- | ---: | --- |"
        );
        for c in group {
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} |",
                c.name,
                c.ty,
                hex_or_dec(c),
                summary(c.doc)
            );
        }
        s.push('\n');
    }
    s.trim_end().to_string() + "\n"
}

/// `CONTRACT.md`'s layout section.
pub fn layout_md() -> String {
    let mut s = String::new();
    for l in layouts() {
        let title = l.type_name.unwrap_or(l.name);
        let _ = writeln!(
            s,
            "### `{title}` — {} bytes, align {}\n\n| offset | size | type | field | meaning |\n| ---: | ---: | --- | --- | --- |",
            l.size, l.align
        );
        for f in l.fields {
            let _ = writeln!(
                s,
                "| {} | {} | {} | `{}` | {} |",
                f.offset,
                f.ty.size(),
                f.ty.spelled(),
                f.name,
                summary(f.doc)
            );
        }
        s.push('\n');
    }
    s.trim_end().to_string() + "\n"
}

fn c_scalar(s: Scalar) -> &'static str {
    match s {
        Scalar::U8 => "uint8_t",
        Scalar::U32 => "uint32_t",
        Scalar::U64 => "uint64_t",
        Scalar::F64 => "double",
        Scalar::Header => "xcav_Header",
    }
}

fn c_const_name(service: &str) -> String {
    service
        .trim_start_matches("xcav/")
        .replace('/', "_")
        .to_uppercase()
}

fn c_value(c: &Constant) -> String {
    if c.ty == "u64" {
        format!("UINT64_C({})", c.value)
    } else {
        format!("{}u", c.value)
    }
}

/// `include/xcav.h`: the messages as C structs (with static size and offset checks), the
/// constants, the service names and type names.
pub fn c_header() -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "/* The xcav wire contract, version {CONTRACT_VERSION}, for C and C++ iceoryx2 clients.\n \
         * Generated from the Rust definitions (shm-types); do not edit: run\n \
         * `UPDATE_CONTRACT=1 cargo test -p shm-types --test generated`. CONTRACT.md explains\n \
         * every field and duty. */\n\
         #ifndef XCAV_H\n#define XCAV_H\n\n#include <stddef.h>\n#include <stdint.h>\n"
    );
    for (title, group) in constant_groups() {
        let _ = writeln!(s, "/* {} */", title.replace('`', ""));
        for c in group {
            let _ = writeln!(s, "#define XCAV_{} {}", c.name, c_value(c));
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "/* Services (event service: name + \"{EVENT_SUFFIX}\") */"
    );
    for x in services() {
        let _ = writeln!(
            s,
            "#define XCAV_SERVICE_{} \"{}\"",
            c_const_name(&x.name),
            x.name
        );
    }
    s.push('\n');
    for l in layouts() {
        let _ = writeln!(s, "/* {} */", summary(l.doc).replace("*/", "* /"));
        if let Some(t) = l.type_name {
            let _ = writeln!(
                s,
                "#define XCAV_{}_TYPE_NAME \"{t}\"",
                c_const_name(&snake(l.name))
            );
        }
        let _ = writeln!(s, "typedef struct xcav_{} {{", l.name);
        for f in l.fields {
            let arr = if f.ty.len > 1 {
                format!("[{}]", f.ty.len)
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "    {} {}{arr}; /* {} */",
                c_scalar(f.ty.scalar),
                f.name,
                summary(f.doc).replace("*/", "* /")
            );
        }
        let _ = writeln!(s, "}} xcav_{};", l.name);
        let _ = writeln!(
            s,
            "_Static_assert(sizeof(xcav_{0}) == {1}, \"xcav_{0} size\");\n\
             _Static_assert(_Alignof(xcav_{0}) == {2}, \"xcav_{0} alignment\");",
            l.name, l.size, l.align
        );
        for f in l.fields {
            let _ = writeln!(
                s,
                "_Static_assert(offsetof(xcav_{0}, {1}) == {2}, \"xcav_{0}.{1} offset\");",
                l.name, f.name, f.offset
            );
        }
        s.push('\n');
    }
    s.push_str("#endif /* XCAV_H */\n");
    s
}

fn snake(name: &str) -> String {
    let mut out = String::new();
    for (i, ch) in name.chars().enumerate() {
        if ch.is_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(ch.to_ascii_uppercase());
    }
    out
}

fn py_type(t: FieldType) -> String {
    let base = match t.scalar {
        Scalar::U8 => "ctypes.c_uint8",
        Scalar::U32 => "ctypes.c_uint32",
        Scalar::U64 => "ctypes.c_uint64",
        Scalar::F64 => "ctypes.c_double",
        Scalar::Header => "Header",
    };
    if t.len > 1 {
        format!("{base} * {}", t.len)
    } else {
        base.to_string()
    }
}

/// `python/xcav_contract.py`: the messages as `ctypes` structures (the payload types
/// iceoryx2's Python bindings take), the constants, the service names and settings.
pub fn python_module() -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\"\"\"The xcav wire contract, version {CONTRACT_VERSION}, for Python iceoryx2 clients.\n\n\
         Generated from the Rust definitions (shm-types); do not edit: run\n\
         `UPDATE_CONTRACT=1 cargo test -p shm-types --test generated`. CONTRACT.md explains every\n\
         field and duty.\n\"\"\"\n\nimport ctypes\n"
    );
    for (title, group) in constant_groups() {
        let _ = writeln!(s, "# {}", title.replace('`', ""));
        for c in group {
            let _ = writeln!(s, "{} = {}", c.name, c.value);
        }
        s.push('\n');
    }
    let _ = writeln!(s, "EVENT_SUFFIX = \"{EVENT_SUFFIX}\"\n");
    let _ = writeln!(
        s,
        "# Every service: name -> (payload type name, max_publishers, history_size, \
         subscriber_max_buffer_size)\nSERVICES = {{"
    );
    for x in services() {
        let _ = writeln!(
            s,
            "    \"{}\": (\"{}\", {}, {}, {}),",
            x.name,
            x.payload,
            x.qos.max_publishers,
            x.qos.history_size,
            x.qos.subscriber_max_buffer_size
        );
    }
    let _ = writeln!(
        s,
        "}}\n\n# Settings of every publish-subscribe service (the others: per service, above)"
    );
    for (k, v) in pubsub_settings() {
        let _ = writeln!(s, "{} = {}", k.to_uppercase(), v.py());
    }
    let _ = writeln!(s, "\n# Settings of every event service");
    for (k, v) in event_settings() {
        let _ = writeln!(s, "EVENT_{} = {v}", k.to_uppercase());
    }
    s.push('\n');
    for l in layouts() {
        let _ = writeln!(s, "\nclass {}(ctypes.Structure):", l.name);
        let _ = writeln!(s, "    \"\"\"{}\"\"\"\n", summary(l.doc).replace('"', "'"));
        let _ = writeln!(s, "    _fields_ = [");
        for f in l.fields {
            let _ = writeln!(s, "        (\"{}\", {}),", f.name, py_type(f.ty));
        }
        let _ = writeln!(s, "    ]");
        if let Some(t) = l.type_name {
            let _ = writeln!(
                s,
                "\n    @staticmethod\n    def type_name() -> str:\n        return \"{t}\""
            );
        }
        let _ = writeln!(
            s,
            "\n\nassert ctypes.sizeof({0}) == {1}, \"{0} size\"\nassert ctypes.alignment({0}) == {2}, \"{0} alignment\"",
            l.name, l.size, l.align
        );
        for f in l.fields {
            let _ = writeln!(
                s,
                "assert {0}.{1}.offset == {2}, \"{0}.{1} offset\"",
                l.name, f.name, f.offset
            );
        }
    }
    s
}
