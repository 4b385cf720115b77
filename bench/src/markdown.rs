//! A `xcav bench ipc --json` report as a Markdown table, so a table in the documentation can be
//! rendered from a checked-in report and checked against it.

use serde_json::Value;

/// A JSON report that is not `xcav bench ipc --json`'s shape, naming the row and field.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReportError {
    /// No `rows` array at the top.
    #[error("a bench report has a `rows` array")]
    NoRows,
    /// A row's field is missing or of the wrong type.
    #[error("rows[{row}]: field `{field}`: not {expected}")]
    Field {
        /// The row's index.
        row: usize,
        /// The field (a path such as `one_way.p50_ns`).
        field: String,
        /// What it should be.
        expected: &'static str,
    },
}

/// One row per cell: transport, payload, bytes, samples and the one-way p50, p90, p99, p99.9
/// and max in µs (one decimal).
pub fn markdown_table(report: &Value) -> Result<String, ReportError> {
    let rows = report["rows"].as_array().ok_or(ReportError::NoRows)?;
    let mut out = String::from(
        "| transport | payload | bytes | n | p50 | p90 | p99 | p99.9 | max |\n\
         | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for (i, r) in rows.iter().enumerate() {
        let bad = |field: &str, expected| ReportError::Field {
            row: i,
            field: field.to_string(),
            expected,
        };
        let text = |key: &str| r[key].as_str().ok_or_else(|| bad(key, "a string"));
        let count = |key: &str| r[key].as_u64().ok_or_else(|| bad(key, "a count"));
        out.push_str(&format!(
            "| {} | {} | {} | {}",
            text("transport")?,
            text("payload")?,
            count("bytes")?,
            count("samples")?
        ));
        for q in ["p50", "p90", "p99", "p999", "max"] {
            let key = format!("{q}_ns");
            let ns = r["one_way"][key.as_str()]
                .as_u64()
                .ok_or_else(|| bad(&format!("one_way.{key}"), "nanoseconds"))?;
            out.push_str(&format!(" | {:.1}", ns as f64 / 1000.0));
        }
        out.push_str(" |\n");
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn one_row_per_cell_in_microseconds() {
        let report = json!({"rows": [{"transport": "tcp", "payload": "plant-state",
            "bytes": 232, "samples": 5, "one_way": {"p50_ns": 14391, "p90_ns": 24847,
            "p99_ns": 57183, "p999_ns": 483327, "max_ns": 483327}}]});
        let t = markdown_table(&report).unwrap();
        assert_eq!(
            t.lines().nth(2),
            Some("| tcp | plant-state | 232 | 5 | 14.4 | 24.8 | 57.2 | 483.3 | 483.3 |")
        );
    }

    #[test]
    fn a_bad_report_names_the_row_and_field() {
        assert_eq!(
            markdown_table(&json!({"rows": 1})),
            Err(ReportError::NoRows)
        );
        let e = markdown_table(&json!({"rows": [{"transport": "tcp", "payload": "x",
            "bytes": 1, "samples": 1, "one_way": {"p50_ns": -1}}]}))
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "rows[0]: field `one_way.p50_ns`: not nanoseconds"
        );
    }
}
