//! The learning-rate schedule: linear warm-up, then cosine decay.

use serde::{Deserialize, Serialize};

/// Linear warm-up to `lr_max` over `warmup_steps`, then a half cosine from
/// `lr_max` to `lr_min` that reaches `lr_min` at `total_steps` (and stays).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CosineSchedule {
    /// Peak learning rate.
    pub lr_max: f64,
    /// Final learning rate.
    pub lr_min: f64,
    /// Warm-up steps (0: none).
    pub warmup_steps: u64,
    /// Total steps.
    pub total_steps: u64,
}

impl CosineSchedule {
    /// The learning rate of step `step` (0-based): `lr_max (step+1)/warmup`
    /// during warm-up, then `lr_min + (lr_max - lr_min) (1 + cos(pi t)) / 2`
    /// with `t = (step - warmup) / (total - warmup)` clamped to `[0, 1]`.
    pub fn lr(&self, step: u64) -> f64 {
        if step < self.warmup_steps {
            return self.lr_max * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1);
        let t = ((step - self.warmup_steps) as f64 / span as f64).min(1.0);
        self.lr_min + (self.lr_max - self.lr_min) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_schedule_endpoints_and_warmup() {
        let s = CosineSchedule {
            lr_max: 1e-3,
            lr_min: 1e-5,
            warmup_steps: 10,
            total_steps: 110,
        };
        assert!((s.lr(0) - 1e-4).abs() < 1e-15);
        assert!((s.lr(4) - 5e-4).abs() < 1e-15);
        assert!((s.lr(9) - 1e-3).abs() < 1e-15);
        assert!((s.lr(10) - 1e-3).abs() < 1e-15);
        // Halfway through the cosine: the mean of max and min.
        assert!((s.lr(60) - (1e-3 + 1e-5) / 2.0).abs() < 1e-12);
        assert!((s.lr(110) - 1e-5).abs() < 1e-15);
        assert!((s.lr(500) - 1e-5).abs() < 1e-15);
        // Monotone after warm-up.
        for k in 10..110 {
            assert!(s.lr(k + 1) <= s.lr(k));
        }
        let flat = CosineSchedule {
            warmup_steps: 0,
            ..s
        };
        assert!((flat.lr(0) - 1e-3).abs() < 1e-15);
    }
}
