//! docs/reliability.md names the test behind every fault it lists: each `path.rs::name` it
//! cites must exist, so it cannot point at a test that is gone; the README links to it.

mod common;

#[test]
fn every_test_the_reliability_section_cites_exists() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    assert!(
        readme.contains("](docs/reliability.md)"),
        "the README links to docs/reliability.md"
    );
    let section = std::fs::read_to_string(common::root().join("docs/reliability.md"))
        .expect("docs/reliability.md");
    let mut cited = 0;
    for cell in section.split('`').skip(1).step_by(2) {
        let Some((file, name)) = cell.split_once(".rs::") else {
            continue;
        };
        let path = common::root().join(format!("{file}.rs"));
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("docs/reliability.md cites {}: {e}", path.display()));
        assert!(
            text.contains(&format!("fn {name}(")),
            "docs/reliability.md cites `{cell}`, which {} does not define",
            path.display()
        );
        cited += 1;
    }
    assert!(cited >= 15, "only {cited} tests cited");
}
