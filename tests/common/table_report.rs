//! Tables kept as reports: a measurement that is not `xcav evaluate`, `xcav latency` or `xcav
//! bench` (the soak, the long fuzzing run, the benchmarks) writes its tables as JSON,
//! `{"measured": …, "how": …, "tables": {NAME: {"columns": [..], "rows": [[..], ..]}}}`, each
//! cell a string as the doc prints it; a doc shows table NAME of FILE under
//! `<!-- table report: FILE NAME -->`, and `tests/readme.rs` checks that it is the rendering
//! (`UPDATE_DOCS=1 cargo test --release --test readme` writes it there).

use serde::Serialize;
use serde_json::{json, Value};

/// One table: its column heads and its rows of cells.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Table {
    pub columns: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// A table with these column heads.
    pub fn new(columns: &[&str]) -> Self {
        Self {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Adds a row (as many cells as columns).
    pub fn row(&mut self, cells: Vec<String>) {
        assert_eq!(cells.len(), self.columns.len(), "{cells:?}");
        self.rows.push(cells);
    }
}

/// A report of named tables, with when and how it was measured.
pub fn report(measured: &str, how: &str, tables: &[(&str, &Table)]) -> Value {
    let tables: serde_json::Map<String, Value> = tables
        .iter()
        .map(|(name, t)| (name.to_string(), json!(t)))
        .collect();
    json!({ "measured": measured, "how": how, "tables": tables })
}

/// Table `name` of `report` as markdown.
pub fn markdown(report: &Value, name: &str) -> Result<String, String> {
    let t = &report["tables"][name];
    let strings = |v: &Value, what: &str| -> Result<Vec<String>, String> {
        v.as_array()
            .ok_or(format!("table `{name}`: no {what}"))?
            .iter()
            .map(|c| {
                c.as_str().map(str::to_string).ok_or(format!(
                    "table `{name}`: a {what} cell that is not a string"
                ))
            })
            .collect()
    };
    let columns = strings(&t["columns"], "columns")?;
    let mut s = format!("| {} |\n", columns.join(" | "));
    s += &format!("|{}\n", " --- |".repeat(columns.len()));
    for row in t["rows"]
        .as_array()
        .ok_or(format!("table `{name}`: no rows"))?
    {
        let cells = strings(row, "row")?;
        if cells.len() != columns.len() {
            return Err(format!("table `{name}`: a row of {} cells", cells.len()));
        }
        s += &format!("| {} |\n", cells.join(" | "));
    }
    Ok(s)
}

/// Writes `report` to `path` whole, so a cut run leaves the old one.
pub fn write(path: &std::path::Path, report: &Value) {
    let text = serde_json::to_string_pretty(report).expect("JSON") + "\n";
    atomic_write::write_atomically(path, text.as_bytes())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}
