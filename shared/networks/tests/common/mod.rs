//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

/// `$SOL_SHARED` or `<workspace>/../shared`.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

/// The models folder.
pub fn models() -> PathBuf {
    shared_dir().join("models")
}

/// Reads a reference PNG as packed RGB.
pub fn read_rgb(path: &std::path::Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap().to_rgb8();
    (img.width() as usize, img.height() as usize, img.into_raw())
}

/// Reference inputs of a model: `(input png, output npy)`.
pub fn references(model: &str) -> Vec<(PathBuf, PathBuf)> {
    let dir = models().join(model).join("reference");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.ok()?.path();
            let name = p.file_name()?.to_str()?.to_string();
            let stem = name.strip_suffix(".input.png")?;
            Some((p.clone(), dir.join(format!("{stem}.output.npy"))))
        })
        .collect();
    v.sort();
    v
}

/// The training path's depth of `x` as bit patterns, to compare two networks exactly.
pub fn forward_bits(net: &sol_networks::DepthNet, x: &candle_core::Tensor) -> Vec<u32> {
    let v: Vec<f32> = net
        .forward(x)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    v.iter().map(|p| p.to_bits()).collect()
}
