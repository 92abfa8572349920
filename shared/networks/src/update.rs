//! A refiner update as bytes: what a learner in another process or on another host (issue 16)
//! sends the inference network, the refiner values of one state with the learning steps
//! behind them, so that a receiver keeps the newest and ignores a late or repeated one.
//!
//! The bytes are a safetensors buffer (the checkpoint's container, in memory): one f32 tensor
//! per refiner in the network's order, and metadata naming the format, the step, the base
//! model (weights fingerprint), rank, α and gain, and the tensor order. A receiver applies it
//! with [`DepthNet::set_refiner_state`], which refuses a state of another model or layout as
//! it refuses such a checkpoint. Only the refiners travel: FastDepth at rank 8 (the default)
//! is 76 tensors, 309 504 bytes of values, 318 336 bytes in all (test
//! `fastdepth_update_round_trips_exactly` in `tests/refiner_state.rs`).
//!
//! [`DepthNet::set_refiner_state`]: crate::DepthNet::set_refiner_state

use crate::checkpoint::{f32_buffers, f32_tensor, RefinerState};
use crate::error::{NetError, Result};
use std::collections::HashMap;

/// The `format` metadata of every update.
pub const UPDATE_FORMAT: &str = "sol-refiner-update-v1";

/// One refiner state with the learning steps that made it.
#[derive(Debug, Clone)]
pub struct RefinerUpdate {
    /// Learning steps behind these values (a receiver keeps the highest it has seen).
    pub step: u64,
    /// The refiner values.
    pub state: RefinerState,
}

fn malformed(message: impl Into<String>) -> NetError {
    NetError::Input(format!("refiner update: {}", message.into()))
}

/// The update as bytes.
pub fn encode_update(update: &RefinerUpdate) -> Result<Vec<u8>> {
    let s = &update.state;
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), UPDATE_FORMAT.to_string());
    meta.insert("step".to_string(), update.step.to_string());
    meta.insert("fingerprint".to_string(), format!("{:016x}", s.fingerprint));
    meta.insert("rank".to_string(), s.rank.to_string());
    // `{:?}` prints the shortest string that parses back to the same f64.
    meta.insert("alpha".to_string(), format!("{:?}", s.alpha));
    meta.insert(
        "scale_shift_gain".to_string(),
        format!("{:?}", s.scale_shift_gain),
    );
    let names: Vec<&str> = s.tensors.iter().map(|(n, _)| n.as_str()).collect();
    meta.insert("order".to_string(), names.join("\n"));
    let bufs = f32_buffers(s.tensors.iter().map(|(n, t)| (n.as_str(), t)))?;
    let views = bufs
        .iter()
        .map(|(n, shape, bytes)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), bytes)
                .map(|v| (n.to_string(), v))
                .map_err(|e| malformed(e.to_string()))
        })
        .collect::<Result<Vec<_>>>()?;
    safetensors::serialize(views, Some(meta)).map_err(|e| malformed(e.to_string()))
}

/// The update `bytes` hold; a buffer that is not one (truncated, another format, a tensor
/// missing or not f32) is an error naming what is wrong.
pub fn decode_update(bytes: &[u8]) -> Result<RefinerUpdate> {
    let (_, header) =
        safetensors::SafeTensors::read_metadata(bytes).map_err(|e| malformed(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let get = |k: &str| {
        meta.get(k)
            .map(String::as_str)
            .ok_or_else(|| malformed(format!("metadata `{k}` missing")))
    };
    let format = get("format")?;
    if format != UPDATE_FORMAT {
        return Err(malformed(format!(
            "format `{format}`, this build reads `{UPDATE_FORMAT}`"
        )));
    }
    let number = |k: &str| -> Result<f64> {
        get(k)?
            .parse()
            .map_err(|e: std::num::ParseFloatError| malformed(format!("`{k}`: {e}")))
    };
    let integer = |k: &str| -> Result<u64> {
        get(k)?
            .parse()
            .map_err(|e: std::num::ParseIntError| malformed(format!("`{k}`: {e}")))
    };
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| malformed(e.to_string()))?;
    let tensors = get("order")?
        .split('\n')
        .filter(|n| !n.is_empty())
        .map(|n| {
            let v = st
                .tensor(n)
                .map_err(|_| malformed(format!("tensor `{n}` missing")))?;
            if v.dtype() != safetensors::Dtype::F32 {
                return Err(malformed(format!(
                    "tensor `{n}` is {:?}, not F32",
                    v.dtype()
                )));
            }
            Ok((n.to_string(), f32_tensor(&v)?))
        })
        .collect::<Result<Vec<_>>>()?;
    if tensors.len() != st.len() {
        return Err(malformed(format!(
            "{} tensors in the buffer, {} in its order",
            st.len(),
            tensors.len()
        )));
    }
    Ok(RefinerUpdate {
        step: integer("step")?,
        state: RefinerState {
            fingerprint: u64::from_str_radix(get("fingerprint")?, 16)
                .map_err(|e| malformed(format!("`fingerprint`: {e}")))?,
            rank: integer("rank")? as usize,
            alpha: number("alpha")?,
            scale_shift_gain: number("scale_shift_gain")?,
            tensors,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor};

    fn update() -> RefinerUpdate {
        let t = |v: Vec<f32>, shape: &[usize]| Tensor::from_vec(v, shape, &Device::Cpu).unwrap();
        RefinerUpdate {
            step: 41,
            state: RefinerState {
                fingerprint: 0xdead_beef_0123_4567,
                rank: 8,
                alpha: 1.0 / 3.0,
                scale_shift_gain: 10.0,
                tensors: vec![
                    // Names out of alphabetical order: the network's order must survive.
                    (
                        "z.lora_a".into(),
                        t(vec![1.5, -0.0, f32::MIN_POSITIVE, 7.0], &[2, 2]),
                    ),
                    ("a.scale".into(), t(vec![0.1, 0.2, 0.3], &[3])),
                ],
            },
        }
    }

    fn values(s: &RefinerState) -> Vec<(String, Vec<usize>, Vec<u32>)> {
        s.tensors
            .iter()
            .map(|(n, t)| {
                let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
                (
                    n.clone(),
                    t.dims().to_vec(),
                    v.iter().map(|x| x.to_bits()).collect(),
                )
            })
            .collect()
    }

    #[test]
    fn an_update_round_trips_bit_for_bit_in_order() {
        let u = update();
        let back = decode_update(&encode_update(&u).unwrap()).unwrap();
        assert_eq!(back.step, 41);
        let (a, b) = (&u.state, &back.state);
        assert_eq!(
            (
                a.fingerprint,
                a.rank,
                a.alpha.to_bits(),
                a.scale_shift_gain.to_bits()
            ),
            (
                b.fingerprint,
                b.rank,
                b.alpha.to_bits(),
                b.scale_shift_gain.to_bits()
            )
        );
        assert_eq!(values(a), values(b));
    }

    #[test]
    fn damaged_or_foreign_buffers_are_errors() {
        let bytes = encode_update(&update()).unwrap();
        for cut in [0, 1, 8, bytes.len() / 2, bytes.len() - 1] {
            let e = decode_update(&bytes[..cut]).unwrap_err().to_string();
            assert!(
                e.starts_with("invalid input: refiner update"),
                "cut {cut}: {e}"
            );
        }
        // A checkpoint-like buffer of another format.
        let other = safetensors::serialize(
            Vec::<(String, safetensors::tensor::TensorView<'_>)>::new(),
            Some(HashMap::from([(
                "format".to_string(),
                "sol-refiners-v1".to_string(),
            )])),
        )
        .unwrap();
        let e = decode_update(&other).unwrap_err().to_string();
        assert!(e.contains("format `sol-refiners-v1`"), "{e}");
    }
}
