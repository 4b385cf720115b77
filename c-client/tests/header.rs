//! `include/xcav_client.h` is what cbindgen makes of this crate's `extern "C"` functions now.
//! Run with `UPDATE_HEADER=1` to rewrite it after changing them. The header is also compiled
//! with the contract's `xcav.h`, as a C program includes both.

use std::path::PathBuf;
use std::process::Command;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn generated() -> String {
    let mut config = cbindgen::Config {
        language: cbindgen::Language::C,
        include_guard: Some("XCAV_CLIENT_H".into()),
        header: Some(
            "/* The xcav client library for C (libxcav_c.a: `cargo build --release -p xcav-c`).\n \
             * Generated from c-client/src by cbindgen; do not edit: run\n \
             * `UPDATE_HEADER=1 cargo test -p xcav-c --test header`. The message structs are\n \
             * those of xcav.h (shm-types/include). */"
                .into(),
        ),
        documentation_style: cbindgen::DocumentationStyle::Doxy,
        no_includes: true,
        sys_includes: vec!["stddef.h".into(), "stdint.h".into()],
        style: cbindgen::Style::Both,
        cpp_compat: true,
        usize_is_size_t: true,
        ..Default::default()
    };
    for (rust, c) in [
        ("XcavNode", "xcav_node"),
        ("XcavSubscriber", "xcav_subscriber"),
        ("XcavPublisher", "xcav_publisher"),
    ] {
        config.export.rename.insert(rust.into(), c.into());
    }
    let mut out = Vec::new();
    cbindgen::Builder::new()
        .with_config(config)
        .with_src(crate_dir().join("src/lib.rs"))
        .generate()
        .expect("cbindgen reads the crate")
        .write(&mut out);
    String::from_utf8(out).expect("a UTF-8 header")
}

#[test]
fn the_header_matches_the_functions() {
    let path = crate_dir().join("include/xcav_client.h");
    let fresh = generated();
    if std::env::var_os("UPDATE_HEADER").is_some() {
        std::fs::write(&path, &fresh).expect("include/ is writable");
    }
    let on_disk = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        on_disk == fresh,
        "{} is out of date: rerun with UPDATE_HEADER=1",
        path.display()
    );
    for f in [
        "xcav_node_create",
        "xcav_subscriber_wait",
        "xcav_publisher_publish",
        "xcav_last_error",
    ] {
        assert!(
            fresh.contains(&format!("{f}(")),
            "{f} missing from the header"
        );
    }
}

#[test]
fn the_header_compiles_with_the_contract_header() {
    let dir = std::env::temp_dir().join(format!("xcav-client-h-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("check.c");
    std::fs::write(
        &src,
        "#include \"xcav.h\"\n#include \"xcav_client.h\"\n\
         int main(void) { xcav_node *n = 0; return xcav_node_create(\"d\", \"c\", &n) == XCAV_OK && n == 0; }\n",
    )
    .unwrap();
    let out = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-c", "-o"])
        .arg(dir.join("check.o"))
        .arg("-I")
        .arg(crate_dir().join("include"))
        .arg("-I")
        .arg(crate_dir().join("../shm-types/include"))
        .arg(&src)
        .output()
        .expect("a C compiler (cc)");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
