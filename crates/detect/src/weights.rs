//! The detector's weight file: what the trainer writes and the detector loads.
//!
//! Layout: the magic `GBDW`, a little-endian `u32` format version, a `u32` header length,
//! the header as JSON ([`WeightHeader`]), then every tensor's values in header order, as
//! little-endian `f16` or `f32`. Batch norms are stored unfolded (gamma, beta, running mean
//! and variance), so a file round-trips exactly through the trainer; the inference path folds
//! them into the convolutions when it loads.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::DetectError;

const MAGIC: &[u8; 4] = b"GBDW";
const VERSION: u32 = 1;
/// A header larger than this is not one of ours.
const MAX_HEADER_BYTES: usize = 16 << 20;

/// How the values are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StoredPrecision {
    /// Half precision: half the size, relative error below 1e-3 (the committed weights).
    F16,
    /// Single precision: exact (checkpoints).
    F32,
}

/// One tensor of the file.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightTensor {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub values: Vec<f32>,
}

impl WeightTensor {
    /// A tensor; panics if the shape does not hold the values (a bug of the caller).
    pub fn new(shape: Vec<usize>, values: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            values.len(),
            "shape {shape:?}"
        );
        Self { shape, values }
    }
}

/// The JSON header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightHeader {
    /// Class names, in the order of the network's class outputs.
    pub classes: Vec<String>,
    /// Anchor sizes `[w, h]` in network-input pixels: the first three for the stride-32
    /// output, the next three for the stride-16 output, and three more for the stride-8
    /// output of a network that has one.
    pub anchors_px: Vec<[f32; 2]>,
    /// Storage precision of the values.
    pub precision: StoredPrecision,
    /// Tensor names and shapes, in storage order.
    pub tensors: Vec<(String, Vec<usize>)>,
    /// How the weights were made (steps, input size, seed, data): for people, not parsed.
    #[serde(default)]
    pub training: serde_json::Value,
}

/// A detector's weights.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorWeights {
    /// Class names.
    pub classes: Vec<String>,
    /// Anchors, see [`WeightHeader::anchors_px`]; their number gives the output scales.
    pub anchors_px: Vec<[f32; 2]>,
    /// Tensors by name.
    pub tensors: BTreeMap<String, WeightTensor>,
    /// Training notes.
    pub training: serde_json::Value,
}

impl DetectorWeights {
    /// Output scales of the network by the anchors: 2 (the paper's) or 3 (with the
    /// stride-8 head); `None` for another number of anchors (a loaded file has one of the two).
    pub fn scales(&self) -> Option<usize> {
        crate::arch::scales_for_anchors(self.anchors_px.len())
    }

    /// The tensor `name`, or an error naming it.
    pub fn tensor(&self, name: &str) -> Result<&WeightTensor, DetectError> {
        self.tensors
            .get(name)
            .ok_or_else(|| DetectError::BadWeights {
                reason: format!("missing tensor {name}"),
            })
    }

    /// The tensor `name`, checked to have `shape`.
    pub fn tensor_shaped(&self, name: &str, shape: &[usize]) -> Result<&WeightTensor, DetectError> {
        let t = self.tensor(name)?;
        if t.shape != shape {
            return Err(DetectError::BadWeights {
                reason: format!("tensor {name} has shape {:?}, expected {shape:?}", t.shape),
            });
        }
        Ok(t)
    }

    /// Serialises to bytes.
    pub fn to_bytes(&self, precision: StoredPrecision) -> Vec<u8> {
        let header = WeightHeader {
            classes: self.classes.clone(),
            anchors_px: self.anchors_px.clone(),
            precision,
            tensors: self
                .tensors
                .iter()
                .map(|(name, t)| (name.clone(), t.shape.clone()))
                .collect(),
            training: self.training.clone(),
        };
        let json = serde_json::to_vec(&header).expect("the header serialises");
        let mut out = Vec::with_capacity(json.len() + 12 + 4 * self.value_count());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&json);
        for t in self.tensors.values() {
            for &v in &t.values {
                match precision {
                    StoredPrecision::F16 => {
                        out.extend_from_slice(&half::f16::from_f32(v).to_le_bytes())
                    }
                    StoredPrecision::F32 => out.extend_from_slice(&v.to_le_bytes()),
                }
            }
        }
        out
    }

    /// Parses bytes written by [`DetectorWeights::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, DetectError> {
        let bad = |reason: String| DetectError::BadWeights { reason };
        if bytes.len() < 12 || &bytes[..4] != MAGIC {
            return Err(bad("not a gaugebot detector weight file".into()));
        }
        let version = u32::from_le_bytes(bytes[4..8].try_into().expect("4 bytes"));
        if version != VERSION {
            return Err(bad(format!("format version {version}, expected {VERSION}")));
        }
        let header_len = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize;
        if header_len > MAX_HEADER_BYTES || 12 + header_len > bytes.len() {
            return Err(bad(format!("header of {header_len} bytes does not fit")));
        }
        let header: WeightHeader = serde_json::from_slice(&bytes[12..12 + header_len])
            .map_err(|e| bad(format!("header: {e}")))?;
        let width = match header.precision {
            StoredPrecision::F16 => 2,
            StoredPrecision::F32 => 4,
        };
        let mut data = &bytes[12 + header_len..];
        let mut tensors = BTreeMap::new();
        for (name, shape) in &header.tensors {
            let count = shape
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d))
                .ok_or_else(|| bad(format!("tensor {name}: shape overflows")))?;
            let need = count
                .checked_mul(width)
                .ok_or_else(|| bad(format!("tensor {name}: shape overflows")))?;
            if data.len() < need {
                return Err(bad(format!("file ends inside tensor {name}")));
            }
            let (chunk, rest) = data.split_at(need);
            data = rest;
            let values = match header.precision {
                StoredPrecision::F16 => chunk
                    .chunks_exact(2)
                    .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                    .collect(),
                StoredPrecision::F32 => chunk
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect(),
            };
            tensors.insert(name.clone(), WeightTensor::new(shape.clone(), values));
        }
        if !data.is_empty() {
            return Err(bad(format!("{} bytes after the last tensor", data.len())));
        }
        if crate::arch::scales_for_anchors(header.anchors_px.len()).is_none() {
            let per = crate::arch::ANCHORS_PER_SCALE;
            return Err(bad(format!(
                "{} anchors, expected {} (the paper's two scales) or {} (with the stride-8 head)",
                header.anchors_px.len(),
                per * crate::arch::PAPER_SCALES,
                per * crate::arch::STRIDES.len()
            )));
        }
        if header.classes.is_empty() {
            return Err(bad("no classes".into()));
        }
        Ok(Self {
            classes: header.classes,
            anchors_px: header.anchors_px,
            tensors,
            training: header.training,
        })
    }

    /// Reads a weight file.
    pub fn load(path: &Path) -> Result<Self, DetectError> {
        let bytes = std::fs::read(path).map_err(|source| DetectError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    /// Writes a weight file (through a temporary file, so a crash never leaves half a file).
    pub fn save(&self, path: &Path, precision: StoredPrecision) -> Result<(), DetectError> {
        let io = |source| DetectError::Io {
            path: path.to_path_buf(),
            source,
        };
        let tmp = path.with_extension("partial");
        std::fs::write(&tmp, self.to_bytes(precision)).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    fn value_count(&self) -> usize {
        self.tensors.values().map(|t| t.values.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DetectorWeights {
        let mut tensors = BTreeMap::new();
        tensors.insert(
            "a.weight".to_string(),
            WeightTensor::new(vec![2, 3], vec![0.5, -1.25, 3.0, 0.0, 1e-3, 7.5]),
        );
        tensors.insert("b.bias".to_string(), WeightTensor::new(vec![1], vec![-2.0]));
        DetectorWeights {
            classes: vec!["gauge".into()],
            anchors_px: vec![[10.0, 12.0]; 6],
            tensors,
            training: serde_json::json!({"steps": 3}),
        }
    }

    #[test]
    fn f32_round_trip_is_exact() {
        let w = sample();
        let back = DetectorWeights::from_bytes(&w.to_bytes(StoredPrecision::F32)).unwrap();
        assert_eq!(back, w);
    }

    #[test]
    fn f16_round_trip_is_close() {
        let w = sample();
        let back = DetectorWeights::from_bytes(&w.to_bytes(StoredPrecision::F16)).unwrap();
        for (name, t) in &w.tensors {
            for (a, b) in t.values.iter().zip(&back.tensors[name].values) {
                assert!(
                    (a - b).abs() <= 1e-3 * a.abs().max(1e-2),
                    "{name}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn truncated_or_foreign_files_are_refused() {
        let bytes = sample().to_bytes(StoredPrecision::F32);
        for cut in [0, 3, 11, bytes.len() - 1] {
            assert!(
                DetectorWeights::from_bytes(&bytes[..cut]).is_err(),
                "cut {cut}"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(DetectorWeights::from_bytes(&longer).is_err());
        assert!(DetectorWeights::from_bytes(b"GIF89a.........").is_err());
    }

    #[test]
    fn nine_anchors_load_as_three_scales_and_other_counts_are_refused() {
        let mut w = sample();
        assert_eq!(w.scales(), Some(2));
        w.anchors_px = vec![[8.0, 8.0]; 9];
        let back = DetectorWeights::from_bytes(&w.to_bytes(StoredPrecision::F32)).unwrap();
        assert_eq!(back.scales(), Some(3));
        w.anchors_px.pop();
        let e = DetectorWeights::from_bytes(&w.to_bytes(StoredPrecision::F32)).unwrap_err();
        assert!(e.to_string().contains("8 anchors"), "{e}");
    }
}
