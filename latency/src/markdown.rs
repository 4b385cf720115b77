//! The latency report's JSON ([`LatencyReport::to_json`](crate::LatencyReport::to_json)) as a
//! Markdown table, so a table in the documentation can be rendered from a checked-in report
//! and checked against it.

use serde_json::Value;

/// A JSON report that is not [`LatencyReport::to_json`](crate::LatencyReport::to_json)'s
/// shape, naming the row and field.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReportError {
    /// No `rows` array at the top.
    #[error("a latency report has a `rows` array")]
    NoRows,
    /// A row's field is missing or of the wrong type.
    #[error("rows[{row}]: field `{field}`: {reason}")]
    Field {
        /// The row's index.
        row: usize,
        /// The field.
        field: String,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// One Markdown row per hop: n, p50, p90, p99, p99.9, max and misses; µs with one decimal,
/// ticks as integers, `–` for a hop without samples.
pub fn markdown_table(report: &Value) -> Result<String, ReportError> {
    let rows = report["rows"].as_array().ok_or(ReportError::NoRows)?;
    let mut out = String::from(
        "| hop | n | p50 | p90 | p99 | p99.9 | max | misses |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for (i, r) in rows.iter().enumerate() {
        let field = |name: &str, reason| ReportError::Field {
            row: i,
            field: name.to_string(),
            reason,
        };
        let hop = r["hop"]
            .as_str()
            .ok_or_else(|| field("hop", "not a string"))?;
        let unit = r["unit"]
            .as_str()
            .ok_or_else(|| field("unit", "not a string"))?;
        let n = r["n"].as_u64().ok_or_else(|| field("n", "not a count"))?;
        let misses = r["misses"]
            .as_u64()
            .ok_or_else(|| field("misses", "not a count"))?;
        let ticks = match unit {
            "us" => false,
            "ticks" => true,
            _ => return Err(field("unit", "neither `us` nor `ticks`")),
        };
        out.push_str(&format!("| {hop} | {n}"));
        for q in ["p50", "p90", "p99", "p999", "max"] {
            let key = format!("{q}_{unit}");
            let v = &r[key.as_str()];
            let cell = match (n, ticks) {
                (0, _) if v.is_null() => "–".to_string(),
                (_, true) => v
                    .as_u64()
                    .ok_or_else(|| field(&key, "not a tick count"))?
                    .to_string(),
                (_, false) => format!(
                    "{:.1}",
                    v.as_f64()
                        .ok_or_else(|| field(&key, "not a number of µs"))?
                ),
            };
            out.push_str(&format!(" | {cell}"));
        }
        out.push_str(&format!(" | {misses} |\n"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn rows_in_us_and_ticks_and_empty_ones() {
        let report = json!({"rows": [
            {"hop": "a → b", "unit": "us", "n": 3, "misses": 1, "p50_us": 1.24, "p90_us": 2.0,
             "p99_us": 3.0, "p999_us": 3.0, "max_us": 3.04},
            {"hop": "w [ticks]", "unit": "ticks", "n": 2, "misses": 0, "p50_ticks": 1,
             "p90_ticks": 1, "p99_ticks": 2, "p999_ticks": 2, "max_ticks": 2},
            {"hop": "none", "unit": "us", "n": 0, "misses": 0, "p50_us": null, "p90_us": null,
             "p99_us": null, "p999_us": null, "max_us": null},
        ]});
        let t = markdown_table(&report).unwrap();
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[2], "| a → b | 3 | 1.2 | 2.0 | 3.0 | 3.0 | 3.0 | 1 |");
        assert_eq!(lines[3], "| w [ticks] | 2 | 1 | 1 | 2 | 2 | 2 | 0 |");
        assert_eq!(lines[4], "| none | 0 | – | – | – | – | – | 0 |");
    }

    #[test]
    fn a_bad_report_names_the_row_and_field() {
        assert_eq!(markdown_table(&json!({})), Err(ReportError::NoRows));
        let e = markdown_table(&json!({"rows": [{"hop": "x", "unit": "us", "n": 1,
            "misses": 0, "p50_us": "fast"}]}))
        .unwrap_err();
        assert_eq!(e.to_string(), "rows[0]: field `p50_us`: not a number of µs");
        let e = markdown_table(&json!({"rows": [{"hop": "x", "unit": "s", "n": 1, "misses": 0}]}))
            .unwrap_err();
        assert!(e.to_string().contains("`unit`"), "{e}");
    }
}
