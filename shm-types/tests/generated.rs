//! The generated parts of the contract — the sections of `CONTRACT.md`, `include/xcav.h` and
//! `python/xcav_contract.py` — equal what the code generates now. Run with `UPDATE_CONTRACT=1`
//! to rewrite them after an intentional change (and bump `CONTRACT_VERSION` for a layout or
//! meaning change). The C header is compiled and the Python module imported, so their own
//! static size and offset checks run.

use std::path::{Path, PathBuf};
use std::process::Command;

use shm_types::generate;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn updating() -> bool {
    std::env::var_os("UPDATE_CONTRACT").is_some()
}

/// Compares (or rewrites) the section between `<!-- generated:NAME -->` and
/// `<!-- /generated:NAME -->` of `doc`.
fn check_section(doc: &mut String, name: &str, content: &str) -> bool {
    let open = format!("<!-- generated:{name} (by `UPDATE_CONTRACT=1 cargo test -p shm-types --test generated`) -->\n");
    let close = format!("<!-- /generated:{name} -->");
    let start = doc
        .find(&open)
        .unwrap_or_else(|| panic!("CONTRACT.md has no `{}`", open.trim()))
        + open.len();
    let end = doc[start..]
        .find(&close)
        .unwrap_or_else(|| panic!("CONTRACT.md does not close `{name}`"))
        + start;
    let fresh = format!("\n{content}\n");
    if doc[start..end] == fresh {
        return true;
    }
    if updating() {
        doc.replace_range(start..end, &fresh);
    }
    false
}

#[test]
fn contract_md_states_the_version_of_the_code() {
    let doc = std::fs::read_to_string(crate_dir().join("CONTRACT.md")).expect("CONTRACT.md");
    let title = doc.lines().next().unwrap_or_default();
    assert_eq!(
        title,
        format!(
            "# The xcav wire contract (version {})",
            shm_types::CONTRACT_VERSION
        )
    );
}

/// The hand-written "Inputs" table names exactly the variables the launcher sets.
#[test]
fn contract_md_lists_the_process_environment() {
    let inputs = testkit::contract_section("### Inputs");
    let rows: Vec<&str> = inputs
        .lines()
        .filter_map(|l| l.strip_prefix("| `XCAV_"))
        .filter_map(|l| l.split('`').next())
        .collect();
    let mut listed: Vec<String> = rows.iter().map(|r| format!("XCAV_{r}")).collect();
    let mut code: Vec<String> = shm_types::PROCESS_ENV
        .iter()
        .map(|s| s.to_string())
        .collect();
    listed.sort();
    code.sort();
    assert_eq!(listed, code);
}

#[test]
fn contract_md_sections_match_the_code() {
    let path = crate_dir().join("CONTRACT.md");
    let mut doc = std::fs::read_to_string(&path).expect("CONTRACT.md");
    let mut stale = Vec::new();
    for (name, content) in [
        ("services", generate::services_md()),
        ("constants", generate::constants_md()),
        ("layout", generate::layout_md()),
    ] {
        if !check_section(&mut doc, name, &content) {
            stale.push(name);
        }
    }
    if updating() {
        std::fs::write(&path, doc).expect("CONTRACT.md is writable");
        return;
    }
    assert!(
        stale.is_empty(),
        "CONTRACT.md sections {stale:?} are out of date: rerun with UPDATE_CONTRACT=1"
    );
}

fn check_file(path: &Path, content: &str) {
    if updating() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, content).unwrap();
        return;
    }
    let on_disk = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        on_disk == content,
        "{} is out of date: rerun with UPDATE_CONTRACT=1",
        path.display()
    );
}

#[test]
fn the_c_header_matches_and_compiles() {
    let path = crate_dir().join("include/xcav.h");
    check_file(&path, &generate::c_header());
    // Its _Static_asserts check every size, alignment and offset against the C compiler.
    let dir = std::env::temp_dir().join(format!("xcav-h-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = dir.join("check.c");
    std::fs::write(
        &src,
        "#include \"xcav.h\"\nint main(void) { return XCAV_CONTRACT_VERSION == 0; }\n",
    )
    .unwrap();
    let out = Command::new("cc")
        .args(["-std=c11", "-Wall", "-Werror", "-I"])
        .arg(path.parent().unwrap())
        .arg(&src)
        .arg("-o")
        .arg(dir.join("check"))
        .output()
        .expect("a C compiler `cc` on PATH");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "xcav.h does not compile:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_python_module_matches_and_imports() {
    let path = crate_dir().join("python/xcav_contract.py");
    check_file(&path, &generate::python_module());
    // Its asserts check every size, alignment and offset against ctypes.
    let out = Command::new("python3")
        .arg("-c")
        .arg("import xcav_contract as x; print(x.CONTRACT_VERSION, x.PlantState.type_name())")
        .env("PYTHONPATH", path.parent().unwrap())
        .output()
        .expect("python3 on PATH");
    assert!(
        out.status.success(),
        "xcav_contract.py does not import:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!(
            "{} xcav.v{}.PlantState",
            shm_types::CONTRACT_VERSION,
            shm_types::CONTRACT_VERSION
        )
    );
}
