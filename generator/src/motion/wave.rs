//! Smooth random signals of time: sums of a few sinusoids.
//!
//! A [`Wave`] is drawn once per sequence and then evaluated at any frame in
//! O(1), which is what makes a frame computable alone. Sinusoids rather than
//! spline knots because their value *and* their largest speed are known in
//! closed form: `|w(t)| ≤ 1` and `|w'(t)| ≤ Σ aᵢ ωᵢ`, so motion bounds follow
//! from the parameters instead of being hoped for.

use std::f64::consts::TAU;

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One term `a · sin(ω t + φ)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Term {
    /// The factor `a`; a wave's amplitudes sum to 1.
    pub amplitude: f64,
    /// Radians per frame.
    pub omega: f64,
    /// The phase `φ` at frame 0, radians.
    pub phase: f64,
}

/// A sum of sinusoids with amplitudes summing to 1, so its value lies in [−1, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wave {
    /// The sinusoids summed.
    pub terms: Vec<Term>,
}

impl Wave {
    /// A wave of `terms` sinusoids with periods drawn log-uniformly from
    /// `periods` (in frames), random phases and random relative amplitudes.
    pub fn sample<R: Rng>(rng: &mut R, terms: usize, periods: (f64, f64)) -> Self {
        let (lo, hi) = (periods.0.ln(), periods.1.ln());
        let mut terms: Vec<Term> = (0..terms)
            .map(|_| Term { amplitude: rng.random_range(0.2..1.0), omega: TAU / rng.random_range(lo..=hi).exp(), phase: rng.random_range(0.0..TAU) })
            .collect();
        let total: f64 = terms.iter().map(|t| t.amplitude).sum();
        for t in &mut terms {
            t.amplitude /= total;
        }
        Wave { terms }
    }

    /// The value at frame `t`, in [−1, 1].
    pub fn at(&self, t: f64) -> f64 {
        self.terms.iter().map(|w| w.amplitude * (w.omega * t + w.phase).sin()).sum()
    }

    /// An upper bound of `|d/dt w(t)|` per frame.
    pub fn max_speed(&self) -> f64 {
        self.terms.iter().map(|w| w.amplitude * w.omega).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::{stream, Tag};

    #[test]
    fn waves_stay_in_range_and_below_their_speed_bound() {
        let mut rng = stream(1, Tag::Head, &[0]);
        for _ in 0..20 {
            let wave = Wave::sample(&mut rng, 3, (30.0, 300.0));
            let bound = wave.max_speed();
            let mut largest = 0f64;
            for t in 0..2000 {
                let (a, b) = (wave.at(t as f64), wave.at(t as f64 + 1.0));
                assert!(a.abs() <= 1.0 + 1e-12);
                largest = largest.max((b - a).abs());
            }
            assert!(largest <= bound, "{largest} > {bound}");
            assert!(largest > 0.2 * bound, "the bound is not loose by orders of magnitude: {largest} vs {bound}");
        }
    }
}
