//! Network latency model of the node → center link: each message is delayed
//! by a Gaussian N(μ, σ), clipped at zero. The paper measured 5G at
//! N(52.7 ms, 7.9 ms) and evaluates N(50, 8), N(100, 8), N(150, 8) ms.

use crate::rng::Rng;

/// Gaussian delay per message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatencyModel {
    pub mean_s: f64,
    pub sd_s: f64,
}

impl LatencyModel {
    /// The paper's measured 5G latency.
    pub const MEASURED_5G: Self = Self {
        mean_s: 0.0527,
        sd_s: 0.0079,
    };

    /// From milliseconds, as the CLI takes them.
    #[must_use]
    pub fn from_ms(mean_ms: f64, sd_ms: f64) -> Self {
        Self {
            mean_s: mean_ms / 1000.0,
            sd_s: sd_ms / 1000.0,
        }
    }

    /// One message's delay in nanoseconds, >= 0.
    pub fn sample_ns(&self, rng: &mut Rng) -> i64 {
        let d = rng.normal(self.mean_s, self.sd_s).max(0.0);
        (d * 1e9).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_follow_the_model_and_are_never_negative() {
        let m = LatencyModel::from_ms(150.0, 8.0);
        let mut rng = Rng::new(5);
        let xs: Vec<i64> = (0..20_000).map(|_| m.sample_ns(&mut rng)).collect();
        let mean = xs.iter().sum::<i64>() as f64 / xs.len() as f64 / 1e6;
        assert!((mean - 150.0).abs() < 0.3, "{mean} ms");
        let wide = LatencyModel::from_ms(1.0, 10.0);
        assert!((0..1000).all(|_| wide.sample_ns(&mut rng) >= 0));
        // Same seed, same delays.
        let a: Vec<i64> = (0..5)
            .scan(Rng::new(9), |r, _| Some(m.sample_ns(r)))
            .collect();
        let b: Vec<i64> = (0..5)
            .scan(Rng::new(9), |r, _| Some(m.sample_ns(r)))
            .collect();
        assert_eq!(a, b);
    }
}
