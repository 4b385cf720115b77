//! Training and test data: a row-major feature matrix plus one output column.

mod csv;

use crate::LmnError;

/// Row-major data: `features[k * n_features + j]` is feature `j` of sample `k`.
///
/// `y` holds one output per sample, or is empty for a dataset without an output
/// column (see [`Dataset::from_csv_path`] with `output_col = None`).
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Names of the feature columns, in order.
    pub feature_names: Vec<String>,
    /// Name of the output column (empty when the data has no output).
    pub output_name: String,
    /// Row-major feature values.
    pub features: Vec<f64>,
    /// Output per sample (empty when the data has no output).
    pub y: Vec<f64>,
}

impl Dataset {
    /// An empty dataset with the given column names.
    pub fn new(feature_names: Vec<String>, output_name: String) -> Self {
        Dataset {
            feature_names,
            output_name,
            features: Vec::new(),
            y: Vec::new(),
        }
    }

    /// Appends one sample. Refuses a wrong length or a non-finite value, naming the column.
    pub fn push(&mut self, features: &[f64], y: f64) -> Result<(), LmnError> {
        let row = self.len();
        if features.len() != self.n_features() {
            return Err(LmnError::Data {
                row,
                column: "<row>".into(),
                reason: format!(
                    "expected {} features, got {}",
                    self.n_features(),
                    features.len()
                ),
            });
        }
        if self.y.len() != row {
            return Err(LmnError::Data {
                row,
                column: self.output_name.clone(),
                reason: "dataset has no output column; cannot push a labelled sample".into(),
            });
        }
        for (j, v) in features.iter().enumerate() {
            if !v.is_finite() {
                return Err(LmnError::Data {
                    row,
                    column: self.feature_names[j].clone(),
                    reason: format!("value {v} is not finite"),
                });
            }
        }
        if !y.is_finite() {
            return Err(LmnError::Data {
                row,
                column: self.output_name.clone(),
                reason: format!("output {y} is not finite"),
            });
        }
        self.features.extend_from_slice(features);
        self.y.push(y);
        Ok(())
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        match self.n_features() {
            0 => self.y.len(),
            n => self.features.len() / n,
        }
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of feature columns.
    pub fn n_features(&self) -> usize {
        self.feature_names.len()
    }

    /// True when every sample has an output value.
    pub fn has_output(&self) -> bool {
        self.y.len() == self.len()
    }

    /// Feature vector of sample `k`.
    ///
    /// # Panics
    /// If `k >= self.len()` (a programming error, like slice indexing).
    pub fn row(&self, k: usize) -> &[f64] {
        let n = self.n_features();
        &self.features[k * n..(k + 1) * n]
    }

    /// Index of the feature called `name`.
    pub fn feature_index(&self, name: &str) -> Option<usize> {
        self.feature_names.iter().position(|f| f == name)
    }

    /// Checks shape and finiteness of everything (for datasets built by hand through the pub fields).
    pub fn validate(&self) -> Result<(), LmnError> {
        let n = self.n_features();
        if n > 0 && self.features.len() % n != 0 {
            return Err(LmnError::field(
                "features",
                format!(
                    "length {} is not a multiple of n_features {n}",
                    self.features.len()
                ),
            ));
        }
        if !self.y.is_empty() && self.y.len() != self.len() {
            return Err(LmnError::field(
                "y",
                format!("length {} but {} feature rows", self.y.len(), self.len()),
            ));
        }
        for (i, v) in self.features.iter().enumerate() {
            if !v.is_finite() {
                return Err(LmnError::Data {
                    row: i / n,
                    column: self.feature_names[i % n].clone(),
                    reason: format!("value {v} is not finite"),
                });
            }
        }
        for (k, v) in self.y.iter().enumerate() {
            if !v.is_finite() {
                return Err(LmnError::Data {
                    row: k,
                    column: self.output_name.clone(),
                    reason: format!("output {v} is not finite"),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_checks_length_and_finiteness() {
        let mut d = Dataset::new(vec!["a".into(), "b".into()], "y".into());
        d.push(&[1.0, 2.0], 3.0).unwrap();
        assert_eq!(d.len(), 1);
        assert_eq!(d.row(0), &[1.0, 2.0]);
        let e = d.push(&[1.0], 3.0).unwrap_err().to_string();
        assert!(e.contains("expected 2 features"), "{e}");
        let e = d.push(&[1.0, f64::NAN], 3.0).unwrap_err().to_string();
        assert!(e.contains("column `b`") && e.contains("row 1"), "{e}");
        let e = d.push(&[1.0, 2.0], f64::INFINITY).unwrap_err().to_string();
        assert!(e.contains("column `y`"), "{e}");
        assert_eq!(d.len(), 1);
        assert!(d.has_output());
        d.validate().unwrap();
    }
}
