//! Versioned JSON model files, weights files and atomic writes.

use crate::model::{InputLayout, Lmn, TrainSummary};
use crate::partition::Partition;
use crate::{LmnError, TrainConfig};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Model file format version written by this build (it reads 1 and 2; 2 added `partition.cut`).
pub const MODEL_FORMAT_VERSION: u32 = 2;
/// Weights file format version written and accepted by this build.
pub const WEIGHTS_FORMAT_VERSION: u32 = 1;
const MODEL_FORMAT_TAG: &str = "lomonet-lmn";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    format_version: u32,
    /// Hex string so that JavaScript-based viewers keep all 64 bits.
    fingerprint: String,
    inputs: Vec<InputFile>,
    output: OutputFile,
    x_inputs: Vec<String>,
    z_inputs: Vec<String>,
    partition: PartitionFile,
    weights: WeightsBlock,
    hyper_parameters: TrainConfig,
    training: TrainSummary,
    metadata: BTreeMap<String, String>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct InputFile {
    name: String,
    unit: String,
    /// Training-box lower bound; also the scaling offset.
    lower: f64,
    /// Training-box upper bound; scale = upper − lower (1 if equal).
    upper: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OutputFile {
    name: String,
    unit: String,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PartitionFile {
    coordinates: String,
    k_sigma: f64,
    /// A crisp cut (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cut: Option<CutFile>,
    leaves: Vec<LeafFile>,
}

/// A crisp cut of the partition.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CutFile {
    /// The z input it cuts.
    input: String,
    /// Where, in scaled coordinates like the leaves (exact round trip for the fingerprint).
    at: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LeafFile {
    lower: Vec<f64>,
    upper: Vec<f64>,
    centre: Vec<f64>,
    sigma: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsBlock {
    coordinates: String,
    /// One row `[w0, w1, …]` per local model.
    values: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
struct VersionProbe {
    format: Option<String>,
    format_version: Option<u32>,
}

const SCALED: &str = "scaled: s = (v - lower) / (upper - lower)";

impl Lmn {
    /// Serialises the model as pretty JSON (deterministic: fixed field order, BTreeMaps).
    pub fn to_json_string(&self) -> Result<String, LmnError> {
        let nz = self.z_idx.len();
        let p = self.n_params();
        let part = &self.partition;
        let leaf = |i: usize, v: &Vec<f64>| v[i * nz..(i + 1) * nz].to_vec();
        let file = ModelFile {
            format: MODEL_FORMAT_TAG.into(),
            format_version: MODEL_FORMAT_VERSION,
            fingerprint: format!("{:#018x}", self.fingerprint),
            inputs: (0..self.n_features())
                .map(|j| InputFile {
                    name: self.feature_names[j].clone(),
                    unit: self.feature_units[j].clone(),
                    lower: self.lower[j],
                    upper: self.upper[j],
                })
                .collect(),
            output: OutputFile {
                name: self.output_name.clone(),
                unit: self.output_unit.clone(),
            },
            x_inputs: self
                .x_idx
                .iter()
                .map(|&j| self.feature_names[j].clone())
                .collect(),
            z_inputs: self
                .z_idx
                .iter()
                .map(|&j| self.feature_names[j].clone())
                .collect(),
            partition: PartitionFile {
                coordinates: SCALED.into(),
                k_sigma: self.k_sigma,
                cut: part.cut.map(|c| CutFile {
                    input: self.feature_names[self.z_idx[c.dim]].clone(),
                    at: c.at,
                }),
                leaves: (0..self.n_models())
                    .map(|i| LeafFile {
                        lower: leaf(i, &part.lower),
                        upper: leaf(i, &part.upper),
                        centre: leaf(i, &part.centre),
                        sigma: leaf(i, &part.sigma),
                    })
                    .collect(),
            },
            weights: WeightsBlock {
                coordinates: SCALED.into(),
                values: self.weights.chunks(p).map(|c| c.to_vec()).collect(),
            },
            hyper_parameters: self.config.clone(),
            training: self.summary.clone(),
            metadata: self.metadata.clone(),
        };
        serde_json::to_string_pretty(&file)
            .map(|t| t + "\n")
            .map_err(|source| LmnError::Serialize {
                what: "model".into(),
                source,
            })
    }

    /// Parses and validates a model (version, dimensions, finiteness, σ > 0, fingerprint).
    pub fn from_json_str(s: &str) -> Result<Lmn, LmnError> {
        Self::from_json_named(s, "model JSON")
    }

    fn from_json_named(s: &str, what: &str) -> Result<Lmn, LmnError> {
        let probe: VersionProbe = serde_json::from_str(s).map_err(|source| LmnError::Parse {
            what: what.into(),
            source,
        })?;
        if probe.format.as_deref() != Some(MODEL_FORMAT_TAG) {
            return Err(LmnError::field(
                "format",
                format!(
                    "expected \"{MODEL_FORMAT_TAG}\", got {:?} ({what})",
                    probe.format
                ),
            ));
        }
        match probe.format_version {
            // Version 2 added the optional `partition.cut`; a version 1 file is one without.
            Some(1 | MODEL_FORMAT_VERSION) => {}
            Some(v) => {
                return Err(LmnError::Version {
                    what: what.into(),
                    found: v,
                    supported: MODEL_FORMAT_VERSION,
                })
            }
            None => return Err(LmnError::field("format_version", "missing")),
        }
        let f: ModelFile = serde_json::from_str(s).map_err(|source| LmnError::Parse {
            what: what.into(),
            source,
        })?;
        let names: Vec<String> = f.inputs.iter().map(|i| i.name.clone()).collect();
        for (j, n) in names.iter().enumerate() {
            if names[..j].contains(n) {
                return Err(LmnError::field(
                    format!("inputs[{j}].name"),
                    format!("duplicate feature name `{n}`"),
                ));
            }
        }
        let resolve = |field: &str, list: &[String]| -> Result<Vec<usize>, LmnError> {
            list.iter()
                .enumerate()
                .map(|(k, n)| {
                    names.iter().position(|x| x == n).ok_or_else(|| {
                        LmnError::field(format!("{field}[{k}]"), format!("unknown input `{n}`"))
                    })
                })
                .collect()
        };
        let x_idx = resolve("x_inputs", &f.x_inputs)?;
        let z_idx = resolve("z_inputs", &f.z_inputs)?;
        let nz = z_idx.len();
        let p = x_idx.len() + 1;
        if f.partition.leaves.is_empty() {
            return Err(LmnError::field("partition.leaves", "no leaves"));
        }
        let (mut lo, mut up, mut ce, mut si) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (i, leaf) in f.partition.leaves.iter().enumerate() {
            for (name, v, dst) in [
                ("lower", &leaf.lower, &mut lo),
                ("upper", &leaf.upper, &mut up),
                ("centre", &leaf.centre, &mut ce),
                ("sigma", &leaf.sigma, &mut si),
            ] {
                if v.len() != nz {
                    return Err(LmnError::field(
                        format!("partition.leaves[{i}].{name}"),
                        format!("has {} entries, expected {nz} (one per z input)", v.len()),
                    ));
                }
                dst.extend_from_slice(v);
            }
        }
        if nz == 0 && f.partition.leaves.len() != 1 {
            return Err(LmnError::field(
                "partition.leaves",
                "a network without z inputs has exactly one leaf",
            ));
        }
        let mut partition = Partition::new(nz, lo, up, ce, si)?;
        if let Some(cut) = &f.partition.cut {
            let dim = f
                .z_inputs
                .iter()
                .position(|n| n == &cut.input)
                .ok_or_else(|| {
                    LmnError::field(
                        "partition.cut.input",
                        format!("`{}` is not a z input", cut.input),
                    )
                })?;
            partition = partition.with_cut(crate::Cut { dim, at: cut.at })?;
        }
        if f.weights.values.len() != partition.n_leaves() {
            return Err(LmnError::field(
                "weights.values",
                format!(
                    "{} rows but {} leaves",
                    f.weights.values.len(),
                    partition.n_leaves()
                ),
            ));
        }
        let mut w = Vec::with_capacity(partition.n_leaves() * p);
        for (i, row) in f.weights.values.iter().enumerate() {
            if row.len() != p {
                return Err(LmnError::field(
                    format!("weights.values[{i}]"),
                    format!(
                        "has {} entries, expected {p} (1 + number of x inputs)",
                        row.len()
                    ),
                ));
            }
            w.extend_from_slice(row);
        }
        let layout = InputLayout {
            feature_units: f.inputs.iter().map(|i| i.unit.clone()).collect(),
            lower: f.inputs.iter().map(|i| i.lower).collect(),
            upper: f.inputs.iter().map(|i| i.upper).collect(),
            feature_names: names,
            output_name: f.output.name,
            output_unit: f.output.unit,
            x_idx,
            z_idx,
        };
        let lmn = Lmn::from_parts(
            layout,
            f.partition.k_sigma,
            partition,
            w,
            f.hyper_parameters,
            f.training,
            f.metadata,
        )?;
        let stored = parse_hex_u64(&f.fingerprint).ok_or_else(|| {
            LmnError::field(
                "fingerprint",
                format!("`{}` is not a hex u64", f.fingerprint),
            )
        })?;
        if stored != lmn.fingerprint {
            return Err(LmnError::field(
                "fingerprint",
                format!(
                    "stored {stored:#018x} but the file's inputs and partition hash to {:#018x}: file corrupted or edited",
                    lmn.fingerprint
                ),
            ));
        }
        Ok(lmn)
    }

    /// Loads and validates a model file.
    pub fn load(path: &Path) -> Result<Lmn, LmnError> {
        let s = read(path)?;
        Self::from_json_named(&s, &path.display().to_string()).map_err(|e| in_file(e, path))
    }

    /// Writes the model atomically (temporary file in the same folder, then rename).
    pub fn save(&self, path: &Path) -> Result<(), LmnError> {
        write_atomic(path, self.to_json_string()?.as_bytes())
    }

    /// The current weights as a stand-alone, fingerprint-tagged file (`updates = 0`).
    pub fn export_weights(&self) -> WeightsFile {
        WeightsFile {
            format_version: WEIGHTS_FORMAT_VERSION,
            fingerprint: self.fingerprint,
            n_models: self.n_models(),
            n_params: self.n_params(),
            weights: self.weights.clone(),
            updates: 0,
        }
    }

    /// Takes weights from a weights file after checking version, fingerprint and shape.
    pub fn import_weights(&mut self, w: &WeightsFile) -> Result<(), LmnError> {
        w.validate()?;
        if w.fingerprint != self.fingerprint {
            return Err(LmnError::FingerprintMismatch {
                expected: self.fingerprint,
                found: w.fingerprint,
            });
        }
        if w.n_models != self.n_models() || w.n_params != self.n_params() {
            return Err(LmnError::field(
                "n_models",
                format!(
                    "weights are {} × {}, model is {} × {}",
                    w.n_models,
                    w.n_params,
                    self.n_models(),
                    self.n_params()
                ),
            ));
        }
        self.set_weights(&w.weights)
    }
}

/// Local-model weights on their own (publishing, checkpoints), tied to a partition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightsFile {
    /// Format version ([`WEIGHTS_FORMAT_VERSION`]).
    pub format_version: u32,
    /// [`Lmn::fingerprint`] of the partition the weights belong to.
    pub fingerprint: u64,
    /// Number of local models.
    pub n_models: usize,
    /// Parameters per local model.
    pub n_params: usize,
    /// Flat row-major `n_models × n_params`, scaled coordinates (see [`Lmn`]).
    pub weights: Vec<f64>,
    /// RLS updates applied since the offline model.
    pub updates: u64,
}

impl WeightsFile {
    /// Checks version, shape and finiteness.
    pub fn validate(&self) -> Result<(), LmnError> {
        if self.format_version != WEIGHTS_FORMAT_VERSION {
            return Err(LmnError::Version {
                what: "weights file".into(),
                found: self.format_version,
                supported: WEIGHTS_FORMAT_VERSION,
            });
        }
        // Checked: a file's n_models × n_params can overflow (and wrap to its length).
        if self.n_models.checked_mul(self.n_params) != Some(self.weights.len()) {
            return Err(LmnError::field(
                "weights",
                format!(
                    "length {} but n_models × n_params = {} × {}",
                    self.weights.len(),
                    self.n_models,
                    self.n_params
                ),
            ));
        }
        if let Some(k) = self.weights.iter().position(|v| !v.is_finite()) {
            return Err(LmnError::field(
                format!("weights[{k}]"),
                format!("must be finite, got {}", self.weights[k]),
            ));
        }
        Ok(())
    }

    /// JSON text (deterministic).
    pub fn to_json_string(&self) -> Result<String, LmnError> {
        serde_json::to_string_pretty(self)
            .map(|t| t + "\n")
            .map_err(|source| LmnError::Serialize {
                what: "weights".into(),
                source,
            })
    }

    /// Parses and validates.
    pub fn from_json_str(s: &str) -> Result<WeightsFile, LmnError> {
        let w: WeightsFile = serde_json::from_str(s).map_err(|source| LmnError::Parse {
            what: "weights JSON".into(),
            source,
        })?;
        w.validate()?;
        Ok(w)
    }

    /// Writes atomically.
    pub fn save(&self, path: &Path) -> Result<(), LmnError> {
        write_atomic(path, self.to_json_string()?.as_bytes())
    }

    /// Loads and validates.
    pub fn load(path: &Path) -> Result<WeightsFile, LmnError> {
        let s = read(path)?;
        let w: WeightsFile = serde_json::from_str(&s).map_err(|source| LmnError::Parse {
            what: path.display().to_string(),
            source,
        })?;
        w.validate().map_err(|e| in_file(e, path))?;
        Ok(w)
    }
}

/// Names `path` in a validation error of its content (the parse and I/O errors already do).
fn in_file(e: LmnError, path: &Path) -> LmnError {
    match e {
        LmnError::InvalidField { field, reason } => LmnError::InvalidField {
            field,
            reason: format!("{reason} (in {})", path.display()),
        },
        LmnError::Version {
            found, supported, ..
        } => LmnError::Version {
            what: path.display().to_string(),
            found,
            supported,
        },
        other => other,
    }
}

fn parse_hex_u64(s: &str) -> Option<u64> {
    u64::from_str_radix(s.strip_prefix("0x")?, 16).ok()
}

fn read(path: &Path) -> Result<String, LmnError> {
    std::fs::read_to_string(path).map_err(|source| LmnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `bytes` whole or not at all ([`atomic_write`]).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LmnError> {
    atomic_write::write_atomically(path, bytes).map_err(|source| LmnError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_cleans_up() {
        let dir = std::env::temp_dir().join(format!("lomonet-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("f.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        let e = write_atomic(&dir.join("missing/x.json"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing/x.json"), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn hex_fingerprint_parses() {
        assert_eq!(parse_hex_u64("0x00000000000000ff"), Some(255));
        assert_eq!(parse_hex_u64("ff"), None);
        assert_eq!(parse_hex_u64("0xzz"), None);
    }

    #[test]
    fn weights_version_is_checked() {
        let w = WeightsFile {
            format_version: 2,
            fingerprint: 1,
            n_models: 1,
            n_params: 1,
            weights: vec![0.0],
            updates: 0,
        };
        assert!(w
            .validate()
            .unwrap_err()
            .to_string()
            .contains("format_version 2"));
    }

    /// Fuzz finding (`weights_mutations`, a deleted line): a weights file whose content was
    /// invalid gave an error without the file's name.
    #[test]
    fn weights_load_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("lomonet-wnames-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("boom.weights.json");
        for text in [
            r#"{"format_version":1,"fingerprint":1,"n_models":2,"n_params":2,"weights":[0.0],"updates":0}"#,
            r#"{"format_version":2,"fingerprint":1,"n_models":1,"n_params":1,"weights":[0.0],"updates":0}"#,
        ] {
            std::fs::write(&p, text).unwrap();
            let e = WeightsFile::load(&p).unwrap_err().to_string();
            assert!(e.contains(&p.display().to_string()), "{e}");
        }
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// n_models × n_params overflowing usize wrapped to the length of the weights in a release
    /// build (2^63 × 2 = 0 took an empty list) and panicked in a debug build.
    #[test]
    fn weights_shape_overflow_is_refused() {
        let text = r#"{"format_version":1,"fingerprint":1,"n_models":9223372036854775808,"n_params":2,"weights":[],"updates":0}"#;
        let e = WeightsFile::from_json_str(text).unwrap_err().to_string();
        assert!(e.contains("n_models × n_params"), "{e}");
    }
}
