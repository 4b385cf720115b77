//! Several runs' latency reports side by side: one row per run, chosen hops' statistics as
//! columns. docs/ compares variants of the stack this way: a comparison file
//! ([`Comparison`], TOML) names the columns and, per run, its label and the checked-in report
//! ([`LatencyReport::to_json`](crate::LatencyReport::to_json)) that the row is rendered from.

use serde::Deserialize;
use serde_json::Value;

use crate::ReportError;

/// A comparison file: the columns and the runs.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// What was compared, how, when (not rendered).
    pub about: String,
    /// The columns after the run's label.
    pub columns: Vec<Column>,
    /// One row each, in order.
    pub runs: Vec<Run>,
}

/// One column: a hop of the report and which of its statistics the cell shows (`a / b`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Column {
    /// The hop, as the report's `hop` names it.
    pub hop: String,
    /// The statistics, in the cell's order.
    pub stats: Vec<Stat>,
    /// The column's header (default: the hop and its statistics).
    #[serde(default)]
    pub header: Option<String>,
}

/// One row: a label and the report it is rendered from.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// The row's label (Markdown).
    pub label: String,
    /// The report's path, relative to the comparison file.
    pub report: String,
}

/// A statistic of a hop.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Stat {
    /// Median.
    P50,
    /// 90th percentile.
    P90,
    /// 99th percentile.
    P99,
    /// 99.9th percentile.
    P999,
    /// Largest sample.
    Max,
    /// Misses as the hop defines them.
    Misses,
}

impl Stat {
    fn name(self) -> &'static str {
        match self {
            Stat::P50 => "p50",
            Stat::P90 => "p90",
            Stat::P99 => "p99",
            Stat::P999 => "p999",
            Stat::Max => "max",
            Stat::Misses => "misses",
        }
    }

    fn header(self) -> &'static str {
        match self {
            Stat::P999 => "p99.9",
            s => s.name(),
        }
    }
}

/// A comparison that cannot be rendered, naming the run and what is wrong.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ComparisonError {
    /// A run's report has no row for a column's hop.
    #[error("run `{run}`: its report has no hop `{hop}`")]
    NoHop {
        /// The run's label.
        run: String,
        /// The hop.
        hop: String,
    },
    /// A run's report is not a latency report.
    #[error("run `{run}`: {source}")]
    Report {
        /// The run's label.
        run: String,
        /// What is wrong.
        source: ReportError,
    },
    /// The comparison file is not valid TOML of this shape.
    #[error("{0}")]
    Parse(String),
    /// A file could not be read or is not JSON.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Not as many reports as runs.
    #[error("{runs} runs but {reports} reports")]
    Count {
        /// Runs in the comparison.
        runs: usize,
        /// Reports given.
        reports: usize,
    },
}

impl Comparison {
    /// Reads a comparison file's text; unknown keys are refused.
    pub fn parse(text: &str) -> Result<Self, ComparisonError> {
        toml::from_str(text).map_err(|e| ComparisonError::Parse(e.to_string()))
    }

    /// The Markdown table of comparison file `file`, each run's report read from its path
    /// relative to the file.
    pub fn render_file(file: &std::path::Path) -> Result<String, ComparisonError> {
        let fail = |path: &std::path::Path, reason: String| ComparisonError::File {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read_to_string(file).map_err(|e| fail(file, e.to_string()))?;
        let cmp = Self::parse(&text).map_err(|e| fail(file, e.to_string()))?;
        let dir = file.parent().unwrap_or(std::path::Path::new("."));
        let reports = cmp
            .runs
            .iter()
            .map(|r| {
                let path = dir.join(&r.report);
                let bytes = std::fs::read(&path).map_err(|e| fail(&path, e.to_string()))?;
                serde_json::from_slice(&bytes).map_err(|e| fail(&path, e.to_string()))
            })
            .collect::<Result<Vec<Value>, _>>()?;
        cmp.markdown_table(&reports)
            .map_err(|e| fail(file, e.to_string()))
    }

    /// The Markdown table: one row per run, `reports[i]` the JSON of `runs[i].report`. µs and
    /// ticks as integers, `–` for a hop without samples.
    pub fn markdown_table(&self, reports: &[Value]) -> Result<String, ComparisonError> {
        if reports.len() != self.runs.len() {
            return Err(ComparisonError::Count {
                runs: self.runs.len(),
                reports: reports.len(),
            });
        }
        let mut out = String::from("| run |");
        for c in &self.columns {
            let stats: Vec<&str> = c.stats.iter().map(|s| s.header()).collect();
            let header = c
                .header
                .clone()
                .unwrap_or_else(|| format!("{} {}", c.hop, stats.join(" / ")));
            out.push_str(&format!(" {header} |"));
        }
        out.push_str("\n| --- |");
        out.push_str(&" ---: |".repeat(self.columns.len()));
        out.push('\n');
        for (run, report) in self.runs.iter().zip(reports) {
            out.push_str(&format!("| {} |", run.label));
            for c in &self.columns {
                let cells = cells(report, c).map_err(|e| match e {
                    Missing::Hop => ComparisonError::NoHop {
                        run: run.label.clone(),
                        hop: c.hop.clone(),
                    },
                    Missing::Report(source) => ComparisonError::Report {
                        run: run.label.clone(),
                        source,
                    },
                })?;
                out.push_str(&format!(" {} |", cells.join(" / ")));
            }
            out.push('\n');
        }
        Ok(out)
    }
}

enum Missing {
    Hop,
    Report(ReportError),
}

/// The column's cells of one report.
fn cells(report: &Value, c: &Column) -> Result<Vec<String>, Missing> {
    let rows = report["rows"]
        .as_array()
        .ok_or(Missing::Report(ReportError::NoRows))?;
    let (i, row) = rows
        .iter()
        .enumerate()
        .find(|(_, r)| r["hop"] == c.hop.as_str())
        .ok_or(Missing::Hop)?;
    let field = |name: String, reason| {
        Missing::Report(ReportError::Field {
            row: i,
            field: name,
            reason,
        })
    };
    let unit = row["unit"]
        .as_str()
        .ok_or_else(|| field("unit".into(), "not a string"))?;
    c.stats
        .iter()
        .map(|&s| {
            if s == Stat::Misses {
                return row["misses"]
                    .as_u64()
                    .map(|m| m.to_string())
                    .ok_or_else(|| field("misses".into(), "not a count"));
            }
            let key = format!("{}_{unit}", s.name());
            match &row[key.as_str()] {
                Value::Null if row["n"] == 0 => Ok("–".to_string()),
                v => v
                    .as_f64()
                    .map(|x| format!("{x:.0}"))
                    .ok_or_else(|| field(key, "not a number")),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn report(p50: f64, misses: u64) -> Value {
        json!({"rows": [
            {"hop": "a → b", "unit": "us", "n": 3, "misses": misses, "p50_us": p50,
             "p90_us": 2.0, "p99_us": 30.4, "p999_us": 31.0, "max_us": 40.0},
            {"hop": "none", "unit": "us", "n": 0, "misses": 0, "p50_us": null, "p90_us": null,
             "p99_us": null, "p999_us": null, "max_us": null},
        ]})
    }

    fn comparison(toml: &str) -> Comparison {
        Comparison::parse(toml).unwrap()
    }

    #[test]
    fn one_row_per_run_and_the_chosen_statistics() {
        let c = comparison(
            r#"
            about = "two runs"
            columns = [{ hop = "a → b", stats = ["p50", "p99"] },
                       { hop = "a → b", stats = ["misses"], header = "late" },
                       { hop = "none", stats = ["p50"] }]
            [[runs]]
            label = "first"
            report = "x.json"
            [[runs]]
            label = "**second**"
            report = "y.json"
            "#,
        );
        let t = c
            .markdown_table(&[report(1.4, 0), report(12.6, 7)])
            .unwrap();
        assert_eq!(
            t,
            "| run | a → b p50 / p99 | late | none p50 |\n\
             | --- | ---: | ---: | ---: |\n\
             | first | 1 / 30 | 0 | – |\n\
             | **second** | 13 / 30 | 7 | – |\n"
        );
    }

    #[test]
    fn a_missing_hop_or_report_names_the_run() {
        let c = comparison(
            r#"
            about = ""
            columns = [{ hop = "c → d", stats = ["p50"] }]
            runs = [{ label = "r", report = "x.json" }]
            "#,
        );
        assert_eq!(
            c.markdown_table(&[report(1.0, 0)]).unwrap_err().to_string(),
            "run `r`: its report has no hop `c → d`"
        );
        assert_eq!(
            c.markdown_table(&[]).unwrap_err(),
            ComparisonError::Count {
                runs: 1,
                reports: 0
            }
        );
        let e = Comparison::parse("about = \"\"\ncolumns = []\nrunz = []").unwrap_err();
        assert!(e.to_string().contains("runz"), "{e}");
    }
}
