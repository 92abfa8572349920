//! Refiner checkpoints: refiner tensors (+ optional Adam moments) in one safetensors file whose
//! metadata names the base model (weights fingerprint), the rank, α and the scale-and-shift gain.
//! Loading refuses a checkpoint written for another base model, rank, α, gain or layer set (a
//! file without a gain entry was written before the gain existed, i.e. with gain 1).

use crate::adam::AdamState;
use crate::error::{NetError, Result};
use crate::fastdepth::DepthNet;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::path::Path;

const FORMAT: &str = "sol-refiners-v1";

/// A snapshot of every refiner tensor: what the adaptation hands to the inference side between
/// two inferences ([`DepthNet::set_refiner_state`]).
#[derive(Debug, Clone)]
pub struct RefinerState {
    /// Fingerprint of the base model's weights.
    pub fingerprint: u64,
    /// Rank of the low-rank refiners.
    pub rank: usize,
    /// LoRA α.
    pub alpha: f64,
    /// Gain of the depthwise scale-and-shift refiners (the stored values mean nothing without it).
    pub scale_shift_gain: f64,
    /// `(name, value)` in the network's order.
    pub tensors: Vec<(String, Tensor)>,
}

impl DepthNet {
    /// Copies the current refiner values (deep copy, safe to send to another thread).
    pub fn refiner_state(&self) -> Result<RefinerState> {
        let init = self
            .refiner_init()
            .ok_or_else(|| NetError::Config("network has no refiners".into()))?;
        let tensors = self
            .named_refiner_vars()
            .into_iter()
            .map(|(n, v)| Ok((n, v.as_tensor().copy()?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(RefinerState {
            fingerprint: self.fingerprint(),
            rank: init.rank,
            alpha: init.alpha,
            scale_shift_gain: init.scale_shift_gain,
            tensors,
        })
    }

    /// Swaps refiner values in (between two inferences); refuses a state of another model.
    pub fn set_refiner_state(&self, state: &RefinerState) -> Result<()> {
        self.check_compatible(state, Path::new("<in-memory state>"))?;
        for ((_, var), (_, t)) in self.named_refiner_vars().iter().zip(&state.tensors) {
            var.set(t)?;
        }
        Ok(())
    }

    fn check_compatible(&self, s: &RefinerState, path: &Path) -> Result<()> {
        let refuse = |reason: String| NetError::CheckpointMismatch {
            path: path.to_path_buf(),
            reason,
        };
        let init = self
            .refiner_init()
            .ok_or_else(|| refuse("network has no refiners".into()))?;
        if s.fingerprint != self.fingerprint() {
            return Err(refuse(format!(
                "written for base model {:016x}, this is {:016x} ({})",
                s.fingerprint,
                self.fingerprint(),
                self.model_dir().display()
            )));
        }
        if s.rank != init.rank
            || s.alpha != init.alpha
            || s.scale_shift_gain != init.scale_shift_gain
        {
            return Err(refuse(format!(
                "rank {} alpha {} scale-shift gain {} in checkpoint, network has rank {} alpha {} \
                 gain {}",
                s.rank, s.alpha, s.scale_shift_gain, init.rank, init.alpha, init.scale_shift_gain
            )));
        }
        let vars = self.named_refiner_vars();
        if vars.len() != s.tensors.len() {
            return Err(refuse(format!(
                "{} tensors, network has {}",
                s.tensors.len(),
                vars.len()
            )));
        }
        for ((vn, v), (sn, t)) in vars.iter().zip(&s.tensors) {
            if vn != sn || v.dims() != t.dims() {
                return Err(refuse(format!(
                    "tensor {sn} {:?} does not match {vn} {:?}",
                    t.dims(),
                    v.dims()
                )));
            }
        }
        Ok(())
    }

    /// Writes the refiners (and the optimiser's moments, step and lr if given) to `path`.
    pub fn save_refiners(&self, path: &Path, adam: Option<&AdamState>) -> Result<()> {
        let state = self.refiner_state()?;
        let mut named: Vec<(String, Tensor)> = state
            .tensors
            .iter()
            .map(|(n, t)| (format!("refiner/{n}"), t.clone()))
            .collect();
        let mut meta = HashMap::new();
        meta.insert("format".to_string(), FORMAT.to_string());
        meta.insert(
            "fingerprint".to_string(),
            format!("{:016x}", state.fingerprint),
        );
        meta.insert("rank".to_string(), state.rank.to_string());
        meta.insert("alpha".to_string(), format!("{:?}", state.alpha));
        meta.insert(
            "scale_shift_gain".to_string(),
            format!("{:?}", state.scale_shift_gain),
        );
        meta.insert("model".to_string(), self.model_dir().display().to_string());
        if let Some(a) = adam {
            let names: Vec<&str> = a.moments.iter().map(|(n, _, _)| n.as_str()).collect();
            for (n, m, v) in &a.moments {
                named.push((format!("adam_m/{n}"), m.clone()));
                named.push((format!("adam_v/{n}"), v.clone()));
            }
            meta.insert("adam_step".to_string(), a.step.to_string());
            meta.insert("adam_lr".to_string(), format!("{:?}", a.lr));
            // Names may be anything the optimiser chose; the order is the optimiser's.
            meta.insert("adam_vars".to_string(), names.join("\n"));
        }
        write_safetensors(path, &named, meta)
    }

    /// Loads refiners from `path` into the network and returns the optimiser state saved
    /// with them (`None` when the file holds none). The state is checked against an
    /// optimiser by [`crate::Adam::restore`].
    pub fn load_refiners(&self, path: &Path) -> Result<Option<AdamState>> {
        let bytes = std::fs::read(path).map_err(|source| NetError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let fmt = |m: String| NetError::Format {
            path: path.to_path_buf(),
            message: m,
        };
        let (_, header) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| fmt(e.to_string()))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let get = |k: &str| {
            meta.get(k)
                .cloned()
                .ok_or_else(|| fmt(format!("metadata `{k}` missing")))
        };
        if get("format")? != FORMAT {
            return Err(fmt(format!("not a {FORMAT} file")));
        }
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| fmt(e.to_string()))?;
        let read = |name: &str| -> Result<Tensor> {
            let v = st.tensor(name).map_err(|_| NetError::MissingTensor {
                path: path.to_path_buf(),
                tensor: name.into(),
            })?;
            f32_tensor(&v)
        };
        let names: Vec<String> = self
            .named_refiner_vars()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        let state = RefinerState {
            fingerprint: u64::from_str_radix(&get("fingerprint")?, 16)
                .map_err(|e| fmt(e.to_string()))?,
            rank: get("rank")?
                .parse()
                .map_err(|e: std::num::ParseIntError| fmt(e.to_string()))?,
            alpha: get("alpha")?
                .parse()
                .map_err(|e: std::num::ParseFloatError| fmt(e.to_string()))?,
            scale_shift_gain: match meta.get("scale_shift_gain") {
                Some(g) => g
                    .parse()
                    .map_err(|e: std::num::ParseFloatError| fmt(e.to_string()))?,
                None => 1.0,
            },
            tensors: names
                .iter()
                .map(|n| Ok((n.clone(), read(&format!("refiner/{n}"))?)))
                .collect::<Result<Vec<_>>>()
                .map_err(|e| match e {
                    NetError::MissingTensor { tensor, .. } => NetError::CheckpointMismatch {
                        path: path.to_path_buf(),
                        reason: format!("tensor {tensor} missing (different layer set)"),
                    },
                    e => e,
                })?,
        };
        self.check_compatible(&state, path)?;
        let adam = match (get("adam_step"), meta.get("adam_vars")) {
            (Ok(step), Some(vars)) => {
                let moments = vars
                    .split('\n')
                    .filter(|n| !n.is_empty())
                    .map(|n| {
                        let m = read(&format!("adam_m/{n}"))?;
                        let v = read(&format!("adam_v/{n}"))?;
                        Ok((n.to_string(), m, v))
                    })
                    .collect::<Result<Vec<_>>>()?;
                Some(AdamState {
                    step: step
                        .parse()
                        .map_err(|e: std::num::ParseIntError| fmt(e.to_string()))?,
                    lr: get("adam_lr")?
                        .parse()
                        .map_err(|e: std::num::ParseFloatError| fmt(e.to_string()))?,
                    moments,
                })
            }
            _ => None,
        };
        self.set_refiner_state(&state)?;
        Ok(adam)
    }
}

/// A tensor's name, shape and little-endian f32 bytes: what a safetensors view borrows.
pub(crate) type F32Buffer = (String, Vec<usize>, Vec<u8>);

/// [`F32Buffer`]s of named tensors (checkpoint files and refiner updates).
pub(crate) fn f32_buffers<'a>(
    named: impl IntoIterator<Item = (&'a str, &'a Tensor)>,
) -> Result<Vec<F32Buffer>> {
    named
        .into_iter()
        .map(|(n, t)| {
            let data: Vec<f32> = t.flatten_all()?.to_vec1()?;
            let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            Ok((n.to_string(), t.dims().to_vec(), bytes))
        })
        .collect()
}

/// A safetensors view's little-endian f32 values as a CPU tensor of its shape (the caller
/// checked the dtype, or wrote the buffer itself).
pub(crate) fn f32_tensor(v: &safetensors::tensor::TensorView<'_>) -> Result<Tensor> {
    let data: Vec<f32> = v
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    Ok(Tensor::from_vec(data, v.shape(), &Device::Cpu)?)
}

/// Writes f32 tensors plus string metadata as safetensors.
fn write_safetensors(
    path: &Path,
    named: &[(String, Tensor)],
    meta: HashMap<String, String>,
) -> Result<()> {
    let bufs = f32_buffers(named.iter().map(|(n, t)| (n.as_str(), t)))?;
    let views = bufs
        .iter()
        .map(|(n, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.clone(), v))
                .map_err(|e| NetError::Format {
                    path: path.to_path_buf(),
                    message: e.to_string(),
                })
        })
        .collect::<Result<Vec<_>>>()?;
    safetensors::serialize_to_file(views, Some(meta), path).map_err(|e| NetError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
