//! Fused activations of the TFLite graphs and their backward masks.

/// Activation fused into a convolution, as named in `graph.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// Identity.
    None,
    /// `max(x, 0)`.
    Relu,
    /// `min(max(x, 0), 6)`.
    Relu6,
}

impl Activation {
    /// Parses the `activation` field of `graph.json`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "none" | "NONE" => Some(Self::None),
            "relu" | "RELU" => Some(Self::Relu),
            "relu6" | "RELU6" => Some(Self::Relu6),
            _ => None,
        }
    }

    /// Applies the activation in place.
    #[inline]
    pub fn apply(self, data: &mut [f32]) {
        match self {
            Self::None => {}
            Self::Relu => data.iter_mut().for_each(|v| *v = v.max(0.0)),
            Self::Relu6 => data.iter_mut().for_each(|v| *v = v.clamp(0.0, 6.0)),
        }
    }

    /// [`Self::mask_grad`] into a new vector: `grad` copied and masked in one pass (bit for
    /// bit the same values as copying, then masking in place).
    pub fn masked_grad(self, out: &[f32], grad: &[f32]) -> Vec<f32> {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is available (checked at runtime just above).
            return unsafe { self.masked_grad_avx2(out, grad) };
        }
        self.masked_grad_generic(out, grad)
    }

    /// AVX2 build of [`Self::masked_grad_generic`] (the same operations: bit for bit equal).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn masked_grad_avx2(self, out: &[f32], grad: &[f32]) -> Vec<f32> {
        self.masked_grad_generic(out, grad)
    }

    #[inline(always)]
    fn masked_grad_generic(self, out: &[f32], grad: &[f32]) -> Vec<f32> {
        let keep = |o: f32| match self {
            Self::None => true,
            Self::Relu => o > 0.0,
            Self::Relu6 => o > 0.0 && o < 6.0,
        };
        match self {
            Self::None => grad.to_vec(),
            _ => grad
                .iter()
                .zip(out)
                .map(|(&g, &o)| if keep(o) { g } else { 0.0 })
                .collect(),
        }
    }

    /// Multiplies `grad` by the activation's derivative, evaluated from the activation's
    /// output `out` (a unit outside the clamped region, zero inside it).
    pub fn mask_grad(self, out: &[f32], grad: &mut [f32]) {
        match self {
            Self::None => {}
            Self::Relu => grad
                .iter_mut()
                .zip(out)
                .for_each(|(g, &o)| *g = if o > 0.0 { *g } else { 0.0 }),
            Self::Relu6 => grad
                .iter_mut()
                .zip(out)
                .for_each(|(g, &o)| *g = if o > 0.0 && o < 6.0 { *g } else { 0.0 }),
        }
    }
}
