//! Loading `weights.safetensors` with shape checks that name the file and tensor.

use crate::error::{NetError, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// All float32 tensors of one weights file, kept as flat vectors with their shapes.
pub struct WeightFile {
    path: PathBuf,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    fingerprint: u64,
}

impl WeightFile {
    /// Reads a safetensors file; every tensor must be f32.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| NetError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| NetError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut tensors = HashMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(NetError::TensorShape {
                    path: path.to_path_buf(),
                    tensor: name,
                    found: shape.clone(),
                    dtype: format!("{:?}", view.dtype()),
                    expected: shape,
                });
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            tensors.insert(name, (shape, data));
        }
        Ok(Self {
            path: path.to_path_buf(),
            tensors,
            fingerprint: fnv1a(&bytes),
        })
    }

    /// The file this was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// FNV-1a hash of the file bytes: identifies the base model in refiner checkpoints.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    /// The tensor `name`, checked to have exactly `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let (found, data) = self
            .tensors
            .get(name)
            .ok_or_else(|| NetError::MissingTensor {
                path: self.path.clone(),
                tensor: name.to_string(),
            })?;
        if found.as_slice() != shape {
            return Err(NetError::TensorShape {
                path: self.path.clone(),
                tensor: name.to_string(),
                found: found.clone(),
                dtype: "F32".into(),
                expected: shape.to_vec(),
            });
        }
        Ok(data.clone())
    }
}

/// 64-bit FNV-1a hash.
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
