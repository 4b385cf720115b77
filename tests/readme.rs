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

/// The text between `<!-- NAME -->` and `<!-- /NAME -->` in `text`.
fn block<'a>(text: &'a str, name: &str) -> &'a str {
    let open = format!("<!-- {name} -->");
    let start = text
        .find(&open)
        .unwrap_or_else(|| panic!("no `{open}` marker"))
        + open.len();
    let end = text[start..]
        .find(&format!("<!-- /{name} -->"))
        .unwrap_or_else(|| panic!("no closing marker of `{name}`"));
    text[start..start + end].trim()
}

#[test]
fn the_readme_targets_are_the_evaluation_reports() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let report =
        std::fs::read_to_string(common::root().join("docs/results.md")).expect("docs/results.md");
    // docs/results.md is `xcav evaluate`'s report.md; its Targets table is the first table
    // after the heading.
    let at = report.find("## Targets").expect("a Targets section");
    let table: String = report[at..]
        .lines()
        .skip(1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("\n");
    assert!(table.lines().count() > 4, "{table}");
    assert_eq!(
        block(&readme, "targets"),
        table,
        "README's Targets table differs from docs/results.md: copy it from there"
    );
}

#[test]
fn the_readme_states_what_the_shipped_models_and_stack_hold() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let models: Vec<lomonet::Lmn> = ["boom", "arm", "bucket"]
        .iter()
        .map(|c| {
            lomonet::Lmn::load(&common::root().join(format!("models/golden/{c}.json")))
                .expect("a shipped model")
        })
        .collect();
    let llms = format!(
        "boom {}, arm {}, bucket {} LLMs",
        models[0].n_models(),
        models[1].n_models(),
        models[2].n_models()
    );
    let rmse: Vec<String> = models
        .iter()
        .map(|m| {
            format!(
                "{:.1}",
                m.train_summary().validation_rmse.expect("validated")
            )
        })
        .collect();
    let rmse = format!("excitation data {} %", rmse.join(" / "));
    let delays: Vec<u64> = models
        .iter()
        .map(|m| m.metadata()["delay_ticks"].parse().expect("ticks"))
        .collect();
    let (lo, hi) = (delays.iter().min().unwrap(), delays.iter().max().unwrap());
    let delay = format!("dead time found by correlation is {lo}–{hi} ticks");
    let stack = xcav_stack::Stack::load(&common::root().join("configs/leveling.toml"))
        .expect("the default stack");
    let preview = format!(
        "previews v_R, a_R by {} s",
        stack.planner.expect("a planner").preview_s
    );
    // README lines wrap: compare with whitespace collapsed.
    let flat = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    for fact in [llms, rmse, delay, preview] {
        assert!(flat.contains(&fact), "README.md should say `{fact}`");
    }
}
