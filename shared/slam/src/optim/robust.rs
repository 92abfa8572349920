//! Robust kernel (Huber) on the information-weighted squared error χ².

/// Huber kernel on χ² = eᵀΩe with threshold `delta` on √χ² (ORB-SLAM's convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Huber {
    /// Threshold on the whitened residual norm √χ²; beyond it the cost grows linearly.
    pub delta: f64,
}

impl Huber {
    /// A kernel whose quadratic zone ends at χ² = `chi2`.
    pub fn from_chi2(chi2: f64) -> Self {
        Self { delta: chi2.sqrt() }
    }

    /// Robust cost ρ(χ²): χ² inside, 2δ√χ² − δ² outside.
    #[inline]
    pub fn cost(&self, chi2: f64) -> f64 {
        let d2 = self.delta * self.delta;
        if chi2 <= d2 {
            chi2
        } else {
            2.0 * self.delta * chi2.sqrt() - d2
        }
    }

    /// IRLS weight ρ'(χ²) applied to the normal equations: 1 inside, δ/√χ² outside.
    #[inline]
    pub fn weight(&self, chi2: f64) -> f64 {
        let d2 = self.delta * self.delta;
        if chi2 <= d2 {
            1.0
        } else {
            self.delta / chi2.sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_is_continuous_and_downweights_outliers() {
        let h = Huber::from_chi2(5.991);
        let d2 = 5.991;
        assert!((h.cost(d2 - 1e-9) - h.cost(d2 + 1e-9)).abs() < 1e-6);
        assert_eq!(h.weight(1.0), 1.0);
        assert!(h.weight(100.0) < 0.25);
        assert!(h.cost(100.0) < 100.0);
    }
}
