//! Summary statistics of an error vector, as `evo` reports them.

use serde::{Deserialize, Serialize};

/// RMSE, mean, median, standard deviation (population), min, max, SSE and count of errors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Root mean square error.
    pub rmse: f64,
    /// Mean error.
    pub mean: f64,
    /// Median error (mean of the two middle values for an even count, as NumPy).
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest error.
    pub min: f64,
    /// Largest error.
    pub max: f64,
    /// Sum of squared errors.
    pub sse: f64,
    /// Number of errors.
    pub count: usize,
}

impl ErrorStats {
    /// Computes the statistics of `errors`; reorders the slice (median by selection).
    /// All zeros for an empty slice.
    pub fn from_errors(errors: &mut [f64]) -> Self {
        let n = errors.len();
        if n == 0 {
            return Self::default();
        }
        let nf = n as f64;
        let sum: f64 = errors.iter().sum();
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = sum / nf;
        let var = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / nf;
        let min = errors.iter().copied().fold(f64::INFINITY, f64::min);
        let max = errors.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Self {
            rmse: (sse / nf).sqrt(),
            mean,
            median: median_in_place(errors),
            std: var.sqrt(),
            min,
            max,
            sse,
            count: n,
        }
    }
}

/// Median of a non-empty slice by selection (reorders it); NaN for an empty slice.
pub fn median_in_place(v: &mut [f64]) -> f64 {
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        hi
    } else {
        let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_match_hand_values() {
        let mut e = [3.0, 1.0, 4.0, 1.0];
        let s = ErrorStats::from_errors(&mut e);
        assert_eq!(s.count, 4);
        assert!((s.mean - 2.25).abs() < 1e-12);
        assert!((s.median - 2.0).abs() < 1e-12);
        assert!((s.rmse - (27.0f64 / 4.0).sqrt()).abs() < 1e-12);
        assert!((s.std - (27.0 / 4.0 - 2.25f64 * 2.25).sqrt()).abs() < 1e-12);
        assert_eq!((s.min, s.max, s.sse), (1.0, 4.0, 27.0));
        assert_eq!(median_in_place(&mut [5.0, 1.0, 3.0]), 3.0);
    }
}
