//! What the README and docs/ state about the code, checked: the tests docs/reliability.md
//! cites exist, the README's targets and model facts are the reports' and files', and the
//! commands it shows are the CLI's.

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

/// `UPDATE_DOCS=1`: the doc checks write what they expect instead of failing.
fn updating_docs() -> bool {
    std::env::var_os("UPDATE_DOCS").is_some()
}

/// The evaluation report docs/results.md must be: `xcav evaluate --render` of its report.json.
const EVALUATE_REPORT: &str = "docs/reports/evaluate.json";

/// `xcav evaluate --render` of [`EVALUATE_REPORT`].
fn rendered_results() -> String {
    let out = std::process::Command::new(common::xcav())
        .args(["evaluate", "--render", EVALUATE_REPORT])
        .current_dir(common::root())
        .output()
        .expect("xcav evaluate --render runs");
    assert!(
        out.status.success(),
        "xcav evaluate --render {EVALUATE_REPORT}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("UTF-8 report")
}

#[test]
fn the_readme_targets_are_the_evaluation_reports() {
    let path = common::root().join("README.md");
    let readme = std::fs::read_to_string(&path).expect("README.md");
    // docs/results.md is this rendering (`the_doc_tables_are_their_reports`); its Targets
    // table is the first table after the heading.
    let report = rendered_results();
    let at = report.find("## Targets").expect("a Targets section");
    let table: String = report[at..]
        .lines()
        .skip(1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .collect::<Vec<_>>()
        .join("\n");
    assert!(table.lines().count() > 4, "{table}");
    let current = block(&readme, "targets");
    if updating_docs() && current != table {
        std::fs::write(&path, readme.replacen(current, &table, 1)).expect("README.md rewritten");
        return;
    }
    assert_eq!(
        current, table,
        "README's Targets table differs from docs/results.md (`UPDATE_DOCS=1 cargo test \
         --release --test readme` writes it)"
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

/// `xcav ARGS… --help`'s text, if it succeeds.
fn try_help(args: &[&str]) -> Option<String> {
    let out = std::process::Command::new(common::xcav())
        .args(args)
        .arg("--help")
        .output()
        .expect("xcav runs");
    out.status
        .success()
        .then(|| String::from_utf8(out.stdout).expect("UTF-8 help"))
}

/// `xcav ARGS… --help`'s text.
fn help(args: &[&str]) -> String {
    try_help(args).unwrap_or_else(|| panic!("`xcav {} --help` fails", args.join(" ")))
}

/// The subcommands a help text lists (its `Commands:` section, `help` left out).
fn listed_commands(help: &str) -> Vec<String> {
    let Some(at) = help.find("Commands:") else {
        return Vec::new();
    };
    help[at..]
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter(|l| !l.starts_with("   ")) // continuation lines of a wrapped description
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect()
}

/// The long options a help text documents (`--name` at the start of an option line).
fn listed_options(help: &str) -> Vec<String> {
    help.lines()
        .map(str::trim_start)
        .filter(|l| l.starts_with('-'))
        .flat_map(|l| {
            l.split(|c: char| c.is_whitespace() || c == ',' || c == '=' || c == '[')
                .filter_map(|w| w.strip_prefix("--"))
                .map(|w| {
                    w.trim_end_matches(|c: char| !c.is_ascii_alphanumeric())
                        .to_string()
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Every `xcav SUB…` (or `cargo run --release -- SUB…`) the README shows, in its code blocks
/// and inline code: the words after `xcav` up to a comment or the end of the span.
fn readme_commands(readme: &str) -> Vec<Vec<String>> {
    let mut spans: Vec<String> = Vec::new();
    let mut prose = String::new();
    let mut in_block = false;
    for line in readme.lines() {
        if line.starts_with("```") {
            in_block = !in_block;
        } else if in_block {
            spans.push(line.split(" #").next().unwrap_or("").to_string());
        } else {
            // Inline code may wrap onto the next line.
            prose.push_str(line);
            prose.push(' ');
        }
    }
    spans.extend(prose.split('`').skip(1).step_by(2).map(str::to_string));
    let mut out = Vec::new();
    for span in spans {
        let words: Vec<&str> = span.split_whitespace().collect();
        for (i, w) in words.iter().enumerate() {
            let rest = if *w == "xcav" {
                &words[i + 1..]
            } else if words[i..].starts_with(&["cargo", "run", "--release", "--"]) {
                &words[i + 4..]
            } else {
                continue;
            };
            if rest
                .first()
                .is_some_and(|s| s.chars().all(|c| c.is_ascii_lowercase() || c == '-'))
            {
                out.push(rest.iter().map(|s| s.to_string()).collect());
            }
        }
    }
    out
}

/// The README's commands are the CLI's: each `xcav SUB` it shows exists with every option it
/// uses there, each subcommand `xcav --help` lists is named in the README, and `xcav --help`
/// fits one screen.
#[test]
fn the_readme_commands_are_the_clis() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let top = help(&[]);
    let lines = top.lines().count();
    assert!(
        lines <= 40,
        "`xcav --help` has {lines} lines (one screen: 40):\n{top}"
    );
    let widest = top.lines().map(|l| l.chars().count()).max().unwrap_or(0);
    assert!(
        widest <= 100,
        "`xcav --help` has a line of {widest} characters:\n{top}"
    );
    let commands = listed_commands(&top);
    assert!(commands.len() >= 10, "{commands:?}\n{top}");
    let shown = readme_commands(&readme);
    for c in &commands {
        assert!(
            shown.iter().any(|s| s[0] == *c),
            "the README names no `xcav {c}` (listed by `xcav --help`)"
        );
    }
    let mut checked = 0;
    for words in &shown {
        // The subcommand path: words while each is a subcommand of the one before.
        let mut path: Vec<&str> = Vec::new();
        let mut text = top.clone();
        for w in words {
            let mut next = path.clone();
            next.push(w);
            if listed_commands(&text).iter().any(|c| c == w) {
                text = help(&next);
            } else if let Some(hidden) = path.is_empty().then(|| try_help(&next)).flatten() {
                // A service the launcher starts (hidden from `xcav --help`).
                text = hidden;
            } else {
                break;
            }
            path = next;
        }
        assert!(
            !path.is_empty(),
            "the README shows `xcav {}`, and `xcav --help` lists no `{}`",
            words.join(" "),
            words[0]
        );
        let options = listed_options(&text);
        for w in words
            .iter()
            .map(|w| w.trim_start_matches('['))
            .filter(|w| w.starts_with("--") && w.len() > 2)
        {
            let name = w.trim_start_matches('-');
            let name = name.split(['=', ']']).next().unwrap_or(name);
            assert!(
                options.iter().any(|o| o == name),
                "the README shows `xcav {}`: `xcav {} --help` has no --{name}",
                words.join(" "),
                path.join(" ")
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} options checked");
}

/// The README leads and links out: it fits in 200 lines.
#[test]
fn the_readme_fits_in_200_lines() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let n = readme.lines().count();
    assert!(n <= 200, "README.md has {n} lines: move detail into docs/");
}

/// The README's bridged-hop costs are the checked-in bench report docs/bridge.md renders
/// (`docs/reports/bench-ipc-bridged.json`), rounded to µs.
#[test]
fn the_readme_bridge_costs_are_the_bench_table() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(common::root().join("docs/reports/bench-ipc-bridged.json"))
            .expect("docs/reports/bench-ipc-bridged.json"),
    )
    .expect("JSON");
    // One-way p50 and p99 of a transport's PlantState cell, in µs, rounded.
    let cell = |transport: &str| -> (u64, u64) {
        let row = report["rows"]
            .as_array()
            .expect("rows")
            .iter()
            .find(|r| r["transport"] == transport && r["payload"] == "plant-state")
            .unwrap_or_else(|| panic!("the bench report has no PlantState row for {transport}"));
        let us = |q: &str| (row["one_way"][q].as_f64().expect("ns") / 1000.0).round() as u64;
        (us("p50_ns"), us("p99_ns"))
    };
    let (z50, z99) = cell("zenoh");
    let (i50, i99) = cell("iox-event");
    let (t50, t99) = cell("tcp");
    let stated = format!(
        "p50 {z50} µs, p99 {z99} µs (the plant's state) against {i50} / {i99} µs for iceoryx2 \
         and {t50} / {t99} µs for TCP"
    );
    assert!(readme.contains(&stated), "the README states `{stated}`");
}

/// The README's bring-up numbers are docs/hardware.md's table, which `tests/e2e/bringup.rs`
/// asserts on.
#[test]
fn the_readme_bring_up_numbers_are_the_guides() {
    let readme = std::fs::read_to_string(common::root().join("README.md")).expect("README.md");
    let guide =
        std::fs::read_to_string(common::root().join("docs/hardware.md")).expect("hardware.md");
    // The speed-tracking cell of the table's row that starts with `models | learning | feedback`.
    let tracking = |row: &str| -> String {
        let line = guide
            .lines()
            .find(|l| l.starts_with(row))
            .unwrap_or_else(|| panic!("docs/hardware.md has no row `{row}`"));
        line.split('|')
            .nth(4)
            .expect("a speed-tracking cell")
            .trim()
            .to_string()
    };
    let golden = tracking("| golden sample (shipped) | no | yes |");
    let brought = tracking("| brought up | no | yes |");
    let stated = format!(
        "speed tracking {golden} with the shipped models, {brought} with the brought-up ones"
    );
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(readme.contains(&stated), "the README states `{stated}`");
}

/// Every table in docs/ under a `<!-- KIND report: PATH -->` line is the rendering of the
/// checked-in JSON report at PATH — `latency`: `xcav latency REC --markdown`
/// (`xcav_latency::markdown_table`), `bench`: `xcav bench ipc --markdown`
/// (`xcav_bench::markdown_table`) —, docs/results.md is `xcav evaluate --render
/// docs/reports/evaluate.json`, and every report in docs/reports/ is some table's source.
#[test]
fn the_doc_tables_are_their_reports() {
    // Each kind renders the file a marker names into its table and lists the files it read.
    type Render = fn(&str) -> Result<(String, Vec<String>), String>;
    fn json(path: &str) -> Result<serde_json::Value, String> {
        let bytes = std::fs::read(common::root().join(path)).map_err(|e| e.to_string())?;
        serde_json::from_slice(&bytes).map_err(|e| e.to_string())
    }
    let kinds: [(&str, Render); 4] = [
        ("table report", |p| {
            let (file, name) = p
                .rsplit_once(' ')
                .ok_or("`table report: FILE TABLE`".to_string())?;
            let table = common::table_report::markdown(&json(file)?, name)?;
            Ok((table, vec![file.to_string()]))
        }),
        ("latency report", |p| {
            let table = xcav_latency::markdown_table(&json(p)?).map_err(|e| e.to_string())?;
            Ok((table, vec![p.to_string()]))
        }),
        ("bench report", |p| {
            let table = xcav_bench::markdown_table(&json(p)?).map_err(|e| e.to_string())?;
            Ok((table, vec![p.to_string()]))
        }),
        ("latency comparison", |p| {
            let file = common::root().join(p);
            let table = xcav_latency::Comparison::render_file(&file).map_err(|e| e.to_string())?;
            let text = std::fs::read_to_string(&file).map_err(|e| e.to_string())?;
            let cmp = xcav_latency::Comparison::parse(&text).map_err(|e| e.to_string())?;
            let dir = std::path::Path::new(p).parent().expect("a folder");
            let mut read = vec![p.to_string()];
            read.extend(
                cmp.runs
                    .iter()
                    .map(|r| dir.join(&r.report).display().to_string()),
            );
            Ok((table, read))
        }),
    ];
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(common::root().join("docs")).expect("docs/") {
        let path = entry.expect("docs/ entry").path();
        if path.extension().is_none_or(|e| e != "md") {
            continue;
        }
        let text = std::fs::read_to_string(&path).expect("a doc");
        let lines: Vec<&str> = text.lines().collect();
        // `UPDATE_DOCS=1`: each stale table is replaced by its rendering (line range, table).
        let updating = updating_docs();
        let mut stale: Vec<(usize, usize, String)> = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            for (kind, render) in kinds {
                let mark = format!("<!-- {kind}: ");
                let Some(source) = line
                    .strip_prefix(&mark)
                    .and_then(|l| l.strip_suffix(" -->"))
                else {
                    continue;
                };
                let (want, read) =
                    render(source).unwrap_or_else(|e| panic!("{}: {source}: {e}", path.display()));
                let start = i
                    + 1
                    + lines[i + 1..]
                        .iter()
                        .take_while(|l| l.trim().is_empty())
                        .count();
                let end = start
                    + lines[start..]
                        .iter()
                        .take_while(|l| l.starts_with('|'))
                        .count();
                let table: String = lines[start..end].iter().map(|l| format!("{l}\n")).collect();
                if updating && table != want {
                    stale.push((start, end, want));
                } else {
                    assert_eq!(
                        table,
                        want,
                        "{}: the table under {source} is not its rendering (`UPDATE_DOCS=1 \
                         cargo test --release --test readme` writes it)",
                        path.display()
                    );
                }
                checked.extend(read);
            }
        }
        if !stale.is_empty() {
            let mut out: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            for (start, end, want) in stale.into_iter().rev() {
                out.splice(start..end, want.lines().map(str::to_string));
            }
            std::fs::write(&path, out.join("\n") + "\n").expect("the doc rewritten");
        }
    }
    // docs/results.md is `xcav evaluate`'s whole report.md, the rendering of its report.json.
    let rendered = rendered_results();
    let results_path = common::root().join("docs/results.md");
    let results = std::fs::read_to_string(&results_path).expect("docs/results.md");
    if updating_docs() && rendered != results {
        std::fs::write(&results_path, &rendered).expect("docs/results.md rewritten");
    } else {
        assert!(
            rendered == results,
            "docs/results.md is not the rendering of {EVALUATE_REPORT}: regenerate both with \
             `xcav evaluate` (report.md and report.json of its --out-dir)"
        );
    }
    checked.push(EVALUATE_REPORT.to_string());
    // Every file under docs/reports/ is read by some table (the experiments' scripts aside).
    let mut folders = vec![std::path::PathBuf::from("docs/reports")];
    while let Some(folder) = folders.pop() {
        for entry in std::fs::read_dir(common::root().join(&folder)).expect("docs/reports/") {
            let entry = entry.expect("entry");
            let path = folder.join(entry.file_name());
            if entry.file_type().expect("file type").is_dir() {
                folders.push(path);
            } else if path.extension().is_none_or(|e| e != "sh") {
                let path = path.display().to_string();
                assert!(checked.contains(&path), "{path} is no table's source");
            }
        }
    }
    assert!(
        checked.len() >= 3,
        "the results, latency and bench tables are checked"
    );
}
