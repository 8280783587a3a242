//! Named tensors with metadata: the one format for weights on the wire, exported
//! policies and checkpoints, stored as safetensors.
//!
//! Matrices are written row-major as [out, in] (what numpy and PyTorch expect), vectors
//! as [n]. Metadata carries the format version, the kind (policy or checkpoint), the
//! architecture as JSON, the policy version and a SHA-256 checksum over every tensor's
//! name, shape and bytes in order. Import checks the checksum, finiteness and that the
//! architecture matches what the caller expects.

use crate::arch::Arch;
use crate::nn::Param;
use crate::real::Real;
use nalgebra::DMatrix;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;

pub const FORMAT_VERSION: &str = "1";

/// Why weights were refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WeightsError {
    #[error("not a safetensors file: {0}")]
    Format(String),
    #[error("metadata `{0}` is missing")]
    MissingMeta(&'static str),
    #[error("format version {0} is not supported (this build reads {FORMAT_VERSION})")]
    Version(String),
    #[error("checksum mismatch: metadata says {expected}, tensors hash to {actual}")]
    Checksum { expected: String, actual: String },
    #[error("tensor `{name}` holds a non-finite value at index {index}")]
    NonFinite { name: String, index: usize },
    #[error("architecture mismatch: {0}")]
    Arch(String),
    #[error("tensor `{0}` is missing")]
    MissingTensor(String),
    #[error("tensor `{name}` has shape {got:?}, expected {want:?}")]
    Shape { name: String, got: Vec<usize>, want: Vec<usize> },
    #[error("tensor `{0}` is not float32")]
    Dtype(String),
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
}

/// Largest weights or checkpoint file read (bytes): far above any navrl network, far
/// below what would hurt to allocate.
pub const MAX_FILE: u64 = 1 << 30;

/// Reads a weights or checkpoint file, refusing one larger than [`MAX_FILE`] before
/// reading it.
pub fn read_file(path: &std::path::Path) -> Result<Bundle, WeightsError> {
    let err = |reason: String| WeightsError::File { path: path.display().to_string(), reason };
    let len = std::fs::metadata(path).map_err(|e| err(e.to_string()))?.len();
    if len > MAX_FILE {
        return Err(err(format!("{len} bytes, more than the {MAX_FILE}-byte limit for a weights file")));
    }
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    Bundle::from_safetensors(&bytes).map_err(|e| err(e.to_string()))
}

#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// Tensors plus string metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Bundle {
    pub meta: BTreeMap<String, String>,
    pub tensors: Vec<Tensor>,
}

impl Bundle {
    pub fn new(kind: &str, arch: &Arch) -> Bundle {
        let mut meta = BTreeMap::new();
        meta.insert("navrl.format".into(), FORMAT_VERSION.into());
        meta.insert("navrl.kind".into(), kind.into());
        meta.insert("navrl.arch".into(), serde_json::to_string(arch).expect("arch serialises"));
        meta.insert("navrl.variant".into(), arch.variant.name().into());
        Bundle { meta, tensors: vec![] }
    }

    /// Adds a parameter under `prefix` (matrices transposed into row-major [out, in]).
    pub fn push_param<T: Real>(&mut self, prefix: &str, p: &Param<T>) {
        self.push_matrix(&format!("{prefix}{}", p.name), &p.value);
    }

    pub fn push_matrix<T: Real>(&mut self, name: &str, m: &DMatrix<T>) {
        let (shape, data) = if m.ncols() == 1 {
            (vec![m.nrows()], m.iter().map(|v| v.to_f32()).collect())
        } else {
            (vec![m.nrows(), m.ncols()], m.transpose().iter().map(|v| v.to_f32()).collect())
        };
        self.tensors.push(Tensor { name: name.into(), shape, data });
    }

    /// Rebuilds a bundle from wire parts (metadata pairs, named row-major tensors).
    pub fn from_parts(meta: impl IntoIterator<Item = (String, String)>, tensors: impl IntoIterator<Item = (String, Vec<usize>, Vec<f32>)>) -> Bundle {
        Bundle { meta: meta.into_iter().collect(), tensors: tensors.into_iter().map(|(name, shape, data)| Tensor { name, shape, data }).collect() }
    }

    pub fn push(&mut self, name: &str, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.push(Tensor { name: name.into(), shape, data });
    }

    pub fn get(&self, name: &str) -> Result<&Tensor, WeightsError> {
        self.tensors.iter().find(|t| t.name == name).ok_or_else(|| WeightsError::MissingTensor(name.into()))
    }

    /// Reads a tensor into a parameter of the same shape.
    pub fn load_param<T: Real>(&self, prefix: &str, p: &mut Param<T>) -> Result<(), WeightsError> {
        let name = format!("{prefix}{}", p.name);
        self.load_matrix(&name, &mut p.value)
    }

    pub fn load_matrix<T: Real>(&self, name: &str, m: &mut DMatrix<T>) -> Result<(), WeightsError> {
        let t = self.get(name)?;
        let want = if m.ncols() == 1 { vec![m.nrows()] } else { vec![m.nrows(), m.ncols()] };
        if t.shape != want {
            return Err(WeightsError::Shape { name: name.into(), got: t.shape.clone(), want });
        }
        let (r, c) = (m.nrows(), m.ncols());
        for i in 0..r {
            for j in 0..c {
                m[(i, j)] = T::of_f32(t.data[i * c + j]);
            }
        }
        Ok(())
    }

    /// SHA-256 over names, shapes and little-endian data, in name order (files may
    /// store tensors in any order).
    pub fn checksum(&self) -> String {
        let mut h = Sha256::new();
        let mut sorted: Vec<&Tensor> = self.tensors.iter().collect();
        sorted.sort_by(|a, b| a.name.cmp(&b.name));
        for t in sorted {
            h.update((t.name.len() as u64).to_le_bytes());
            h.update(t.name.as_bytes());
            for d in &t.shape {
                h.update((*d as u64).to_le_bytes());
            }
            for v in &t.data {
                h.update(v.to_le_bytes());
            }
        }
        h.finalize().iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Stamps the checksum into the metadata.
    pub fn seal(&mut self) {
        let c = self.checksum();
        self.meta.insert("navrl.checksum".into(), c);
    }

    /// Checksum, finiteness and format version.
    pub fn verify(&self) -> Result<(), WeightsError> {
        let v = self.meta.get("navrl.format").ok_or(WeightsError::MissingMeta("navrl.format"))?;
        if v != FORMAT_VERSION {
            return Err(WeightsError::Version(v.clone()));
        }
        let expected = self.meta.get("navrl.checksum").ok_or(WeightsError::MissingMeta("navrl.checksum"))?;
        let actual = self.checksum();
        if *expected != actual {
            return Err(WeightsError::Checksum { expected: expected.clone(), actual });
        }
        for t in &self.tensors {
            if let Some(i) = t.data.iter().position(|v| !v.is_finite()) {
                return Err(WeightsError::NonFinite { name: t.name.clone(), index: i });
            }
            if t.shape.iter().product::<usize>() != t.data.len() {
                return Err(WeightsError::Format(format!("tensor `{}` has {} values for shape {:?}", t.name, t.data.len(), t.shape)));
            }
        }
        Ok(())
    }

    /// The architecture in the metadata, checked against `expect` when given.
    pub fn arch(&self, expect: Option<&Arch>) -> Result<Arch, WeightsError> {
        let s = self.meta.get("navrl.arch").ok_or(WeightsError::MissingMeta("navrl.arch"))?;
        let a: Arch = serde_json::from_str(s).map_err(|e| WeightsError::Arch(format!("unreadable: {e}")))?;
        a.check_bounds().map_err(WeightsError::Arch)?;
        if let Some(want) = expect {
            if a != *want {
                return Err(WeightsError::Arch(format!(
                    "weights are {} (zdim {}, latent {}, hidden {}), this consumer runs {} (zdim {}, latent {}, hidden {})",
                    a.variant.name(), a.zdim(), a.latent, a.hidden, want.variant.name(), want.zdim(), want.latent, want.hidden
                )));
            }
        }
        Ok(a)
    }

    /// Networks are built before their tensors load: an architecture whose hidden
    /// layer alone needs more values than the bundle holds is refused before anything
    /// that large is allocated.
    pub fn check_fits(&self, a: &Arch) -> Result<(), WeightsError> {
        let held: usize = self.tensors.iter().map(|t| t.data.len()).sum();
        let needed = a.hidden * a.hidden;
        if needed > held {
            return Err(WeightsError::Arch(format!("architecture declares hidden {} ({needed} weights in one layer), the bundle holds {held} values in all", a.hidden)));
        }
        Ok(())
    }

    pub fn version(&self) -> u64 {
        self.meta.get("navrl.policy_version").and_then(|v| v.parse().ok()).unwrap_or(0)
    }

    pub fn set_version(&mut self, v: u64) {
        self.meta.insert("navrl.policy_version".into(), v.to_string());
    }

    pub fn to_safetensors(&self) -> Vec<u8> {
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = self
            .tensors
            .iter()
            .map(|t| {
                let bytes: &[u8] = bytemuck_f32(&t.data);
                (t.name.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, t.shape.clone(), bytes).expect("shape matches data"))
            })
            .collect();
        let meta: std::collections::HashMap<String, String> = self.meta.clone().into_iter().collect();
        canonical_header(safetensors::serialize(views, Some(meta)).expect("tensors serialise"))
    }

    /// Parses safetensors bytes and verifies them (checksum, finiteness, version).
    pub fn from_safetensors(bytes: &[u8]) -> Result<Bundle, WeightsError> {
        let (_, md) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| WeightsError::Format(e.to_string()))?;
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| WeightsError::Format(e.to_string()))?;
        let meta: BTreeMap<String, String> = md.metadata().clone().unwrap_or_default().into_iter().collect();
        // File order (by data offset), which is deterministic for a given writer.
        let mut infos: Vec<(String, usize)> = md.tensors().into_iter().map(|(k, i)| (k, i.data_offsets.0)).collect();
        infos.sort_by_key(|(_, off)| *off);
        let mut tensors = Vec::with_capacity(infos.len());
        for (name, _) in infos {
            let v = st.tensor(&name).map_err(|e| WeightsError::Format(e.to_string()))?;
            if v.dtype() != safetensors::Dtype::F32 {
                return Err(WeightsError::Dtype(name));
            }
            let data = v.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            tensors.push(Tensor { name, shape: v.shape().to_vec(), data });
        }
        let b = Bundle { meta, tensors };
        b.verify()?;
        Ok(b)
    }
}

/// Views f32 data as little-endian bytes (every target navrl supports is little-endian).
fn bytemuck_f32(v: &[f32]) -> &[u8] {
    #[cfg(target_endian = "big")]
    compile_error!("navrl's weight files assume a little-endian machine");
    // SAFETY: f32 has no padding and any byte pattern is a valid u8; the length is
    // exactly the f32 slice's size in bytes.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u8, std::mem::size_of_val(v)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Bundle {
        let mut b = Bundle::new("policy", &Arch::default());
        b.push_matrix("m", &DMatrix::<f32>::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
        b.push_matrix("v", &DMatrix::<f32>::from_row_slice(2, 1, &[7.0, 8.0]));
        b.set_version(3);
        b.seal();
        b
    }

    #[test]
    fn round_trip_is_exact_and_row_major() {
        let b = sample();
        let bytes = b.to_safetensors();
        let mut back = Bundle::from_safetensors(&bytes).unwrap();
        assert_eq!(back.checksum(), b.checksum());
        back.tensors.sort_by(|x, y| x.name.cmp(&y.name));
        assert_eq!(back.meta, b.meta);
        assert_eq!(back.tensors, b.tensors);
        assert_eq!(back.get("m").unwrap().data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(back.version(), 3);
        let mut m = DMatrix::<f64>::zeros(2, 3);
        back.load_matrix("m", &mut m).unwrap();
        assert_eq!(m[(1, 0)], 4.0);
    }

    #[test]
    fn rejects_tampering_nan_and_mismatch() {
        let mut b = sample();
        b.tensors[0].data[0] = 9.0;
        assert!(matches!(b.verify(), Err(WeightsError::Checksum { .. })));
        b.tensors[0].data[0] = f32::NAN;
        b.seal();
        assert!(matches!(b.verify(), Err(WeightsError::NonFinite { .. })));
        let b = sample();
        let other = Arch { hidden: 64, ..Arch::default() };
        assert!(matches!(b.arch(Some(&other)), Err(WeightsError::Arch(_))));
        assert!(b.arch(Some(&Arch::default())).is_ok());
        assert!(Bundle::from_safetensors(b"garbage").is_err());
        let mut m = DMatrix::<f32>::zeros(3, 2);
        assert!(matches!(b.load_matrix("m", &mut m), Err(WeightsError::Shape { .. })));
    }
}

/// The safetensors crate writes the metadata from a `HashMap`, in a new order every
/// process; rewriting the header with sorted keys makes equal bundles equal bytes, so a
/// reproduced run can be checked with `cmp` or a hash.
fn canonical_header(bytes: Vec<u8>) -> Vec<u8> {
    use std::collections::BTreeMap;
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8-byte length")) as usize;
    let mut header: BTreeMap<String, serde_json::Value> = serde_json::from_slice(&bytes[8..8 + n]).expect("the crate writes a JSON object");
    if let Some(meta) = header.remove("__metadata__") {
        let sorted: BTreeMap<String, String> = serde_json::from_value(meta).expect("metadata is string to string");
        header.insert("__metadata__".into(), serde_json::to_value(sorted).expect("strings serialise"));
    }
    let mut json = serde_json::to_string(&header).expect("JSON serialises");
    // The first tensor stays 8-byte aligned, as the crate leaves it.
    while json.len() % 8 != 0 {
        json.push(' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(json.as_bytes());
    out.extend_from_slice(&bytes[8 + n..]);
    out
}
