//! Minimal CSV reader: a header line, comma-separated numeric cells, errors naming line and column.

use super::Dataset;
use crate::LmnError;
use std::path::Path;

impl Dataset {
    /// Reads the named columns of a CSV file with a header line (plain comma-separated cells;
    /// a quoted cell must not contain a comma).
    ///
    /// `output_col = None` gives a dataset without outputs (`y` empty). Blank lines are
    /// skipped; cells may be wrapped in double quotes. A missing column, a non-numeric or
    /// non-finite cell, a short row or an empty file is an error that names the line
    /// (1-based, the header is line 1) and the column.
    pub fn from_csv_path(
        path: impl AsRef<Path>,
        feature_cols: &[&str],
        output_col: Option<&str>,
    ) -> Result<Dataset, LmnError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| LmnError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        parse(&text, feature_cols, output_col).map_err(|reason| LmnError::Csv {
            path: path.to_path_buf(),
            reason,
        })
    }

    /// Like [`Dataset::from_csv_path`] on text in memory (the error's path is `<memory>`).
    pub fn from_csv_str(
        text: &str,
        feature_cols: &[&str],
        output_col: Option<&str>,
    ) -> Result<Dataset, LmnError> {
        parse(text, feature_cols, output_col).map_err(|reason| LmnError::Csv {
            path: "<memory>".into(),
            reason,
        })
    }
}

/// The parser; errors are plain reasons that the callers tag with the source.
fn parse(text: &str, feature_cols: &[&str], output_col: Option<&str>) -> Result<Dataset, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| "empty file: no header line".to_string())?;
    let names: Vec<String> = header.split(',').map(|c| unquote(c).to_string()).collect();
    let find = |col: &str| -> Result<usize, String> {
        names
            .iter()
            .position(|n| n == col)
            .ok_or_else(|| format!("missing column `{col}` (header has: {})", names.join(", ")))
    };
    let feat_idx = feature_cols
        .iter()
        .map(|c| find(c))
        .collect::<Result<Vec<_>, _>>()?;
    let out_idx = output_col.map(find).transpose()?;
    let mut data = Dataset::new(
        feature_cols.iter().map(|s| s.to_string()).collect(),
        output_col.unwrap_or("").to_string(),
    );
    let mut cells: Vec<&str> = Vec::with_capacity(names.len());
    for (line_no, line) in lines {
        cells.clear();
        cells.extend(line.split(','));
        if cells.len() != names.len() {
            return Err(format!(
                "line {line_no}: expected {} cells as in the header, got {}",
                names.len(),
                cells.len()
            ));
        }
        let cell = |idx: usize| -> Result<f64, String> {
            let raw = unquote(cells[idx]);
            let v: f64 = raw.parse().map_err(|_| {
                format!(
                    "line {line_no}, column `{}` (column {}): cannot parse `{raw}` as a number",
                    names[idx],
                    idx + 1
                )
            })?;
            if !v.is_finite() {
                return Err(format!(
                    "line {line_no}, column `{}` (column {}): value `{raw}` is not finite",
                    names[idx],
                    idx + 1
                ));
            }
            Ok(v)
        };
        for &j in &feat_idx {
            data.features.push(cell(j)?);
        }
        if let Some(o) = out_idx {
            data.y.push(cell(o)?);
        }
    }
    if data.is_empty() && (!feature_cols.is_empty() || out_idx.is_some()) {
        return Err("no data rows after the header".to_string());
    }
    Ok(data)
}

fn unquote(cell: &str) -> &str {
    let c = cell.trim();
    c.strip_prefix('"')
        .and_then(|c| c.strip_suffix('"'))
        .unwrap_or(c)
        .trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_named_columns_in_requested_order() {
        let d =
            Dataset::from_csv_str("a,\"b\",y\n1,2,3\r\n\n4,5,6\n", &["b", "a"], Some("y")).unwrap();
        assert_eq!(d.feature_names, vec!["b", "a"]);
        assert_eq!(d.features, vec![2.0, 1.0, 5.0, 4.0]);
        assert_eq!(d.y, vec![3.0, 6.0]);
        let d = Dataset::from_csv_str("a,y\n1,2\n", &["a"], None).unwrap();
        assert!(d.y.is_empty());
        assert_eq!(d.len(), 1);
        assert!(!d.has_output());
    }

    fn csv_err(text: &str, cols: &[&str], y: Option<&str>) -> String {
        Dataset::from_csv_str(text, cols, y)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = csv_err("a,y\n1,2\n1,x\n", &["a"], Some("y"));
        assert!(
            e.contains("line 3") && e.contains("column `y`") && e.contains("`x`"),
            "{e}"
        );
        let e = csv_err("a,y\n1,2\n", &["b"], Some("y"));
        assert!(e.contains("missing column `b`"), "{e}");
        let e = csv_err("", &["a"], None);
        assert!(e.contains("empty file"), "{e}");
        let e = csv_err("a,y\n", &["a"], Some("y"));
        assert!(e.contains("no data rows"), "{e}");
        let e = csv_err("a,y\n1\n", &["a"], Some("y"));
        assert!(
            e.contains("line 2") && e.contains("expected 2 cells"),
            "{e}"
        );
        let e = csv_err("a,y\nNaN,1\n", &["a"], Some("y"));
        assert!(e.contains("not finite") && e.contains("column `a`"), "{e}");
    }
}
