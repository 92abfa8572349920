//! Sparse depth densification (SDD, paper §III-C): triangulate the SLAM's matches with its
//! relative pose, then densify grid- and class-wise.

pub mod densify;
pub mod triangulate;

pub use densify::{rasterise_sparse, Densifier, DensifyParams, DensifyStats};
pub use triangulate::{
    triangulate, PixelMatch, SparsePoint, TriangulationParams, TriangulationStats,
};
