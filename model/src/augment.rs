//! Photometric augmentation of the training images: gain, contrast, saturation, white
//! balance, blur and sensor noise, drawn anew for every view of every sample at every epoch.
//!
//! Only the pixels change, so every label stays exact. Geometric augmentation (crops, flips,
//! rotations) is left out on purpose: it would move the cameras away from the rig's, which
//! the reprojection loss could follow (the intrinsics travel with each sample) but the
//! triangulated regions ([`crate::triangulation`]) cannot, since they use the training
//! split's one rig.
//!
//! On the 480 one-frame placements of `scripts/results-table/run.sh` the network places the
//! training frames' regions three times as precisely as the held-out ones (model/README.md,
//! "Triangulated regions"): it memorises images. Augmentation makes the same placement a new
//! image at every epoch. Measured on 1440 placements (model/README.md, "Three times the
//! placements" and "Triangulated regions on three times the placements"), it costs 2.5 mm at
//! step 800 and pays 2.4 mm by step 1600 with the regions triangulated, so `cpu-small` uses
//! [`Augmentation::photometric`].

use image::{ImageBuffer, Luma};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::data::{Example, MEAN, STD};
use crate::ModelError;

/// How strongly the images vary; every field at 0 (the default) leaves them untouched.
/// Each view draws its factors independently, uniformly within the ranges.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augmentation {
    /// Gain: the intensities are scaled by a factor in `[1 − b, 1 + b]` (exposure).
    pub brightness: f32,
    /// Contrast about the view's mean intensity, a factor in `[1 − c, 1 + c]`.
    pub contrast: f32,
    /// Colour saturation, blended with the grey image by a factor in `[1 − s, 1 + s]`.
    pub saturation: f32,
    /// Per-channel gain (white balance), each in `[1 − w, 1 + w]`.
    pub white_balance: f32,
    /// Gaussian blur: with probability one half, a standard deviation in `(0, blur]` pixels of
    /// the network's input (defocus and motion the renderer does not simulate).
    pub blur: f32,
    /// Gaussian noise on every pixel of a standard deviation in `[0, noise]` (in units of
    /// the full intensity range).
    pub noise: f32,
}

impl Augmentation {
    /// Ranges that change a view visibly without hiding the hands (the augmented run of
    /// model/README.md, "Three times the placements").
    pub fn photometric() -> Self {
        Augmentation { brightness: 0.4, contrast: 0.3, saturation: 0.3, white_balance: 0.1, blur: 1.0, noise: 0.03 }
    }

    /// Whether any field changes an image.
    pub fn is_identity(&self) -> bool {
        *self == Self::default()
    }

    /// Rejects ranges no image can take, naming the field.
    pub fn check(&self) -> Result<(), ModelError> {
        const FRACTION: (f32, &str) = (1.0, "between 0 and 1");
        let fields = [
            ("augment.brightness", self.brightness, FRACTION),
            ("augment.contrast", self.contrast, FRACTION),
            ("augment.saturation", self.saturation, FRACTION),
            ("augment.white_balance", self.white_balance, FRACTION),
            ("augment.blur", self.blur, (f32::MAX, "0 or more (pixels)")),
            ("augment.noise", self.noise, FRACTION),
        ];
        for (field, value, (max, expected)) in fields {
            if !(0.0..=max).contains(&value) {
                return Err(ModelError::Config { field, value: value.to_string(), expected });
            }
        }
        Ok(())
    }

    /// Changes every view of `example` with factors drawn from `rng`.
    pub fn apply(&self, example: &mut Example, rng: &mut ChaCha8Rng) {
        if self.is_identity() {
            return;
        }
        let plane = (example.size * example.size) as usize;
        for view in example.images.chunks_exact_mut(3 * plane) {
            self.apply_view(view, example.size, rng);
        }
    }

    /// One normalised `[3, size, size]` view: back to intensities in [0, 1], changed,
    /// clamped, normalised again.
    fn apply_view(&self, view: &mut [f32], size: u32, rng: &mut ChaCha8Rng) {
        let plane = (size * size) as usize;
        let mut factor = |range: f32| if range > 0.0 { rng.random_range(1.0 - range..=1.0 + range) } else { 1.0 };
        let gain = factor(self.brightness);
        let contrast = factor(self.contrast);
        let saturation = factor(self.saturation);
        let balance = [factor(self.white_balance), factor(self.white_balance), factor(self.white_balance)];
        for (c, channel) in view.chunks_exact_mut(plane).enumerate() {
            for v in channel {
                *v = (*v * STD[c] + MEAN[c]) * gain * balance[c];
            }
        }
        // Rec. 601 luma: the grey image that saturation blends with.
        let grey: Vec<f32> = (0..plane).map(|i| 0.299 * view[i] + 0.587 * view[plane + i] + 0.114 * view[2 * plane + i]).collect();
        let mean = grey.iter().sum::<f32>() / plane as f32;
        for channel in view.chunks_exact_mut(plane) {
            for (v, g) in channel.iter_mut().zip(&grey) {
                *v = (g + saturation * (*v - g) - mean) * contrast + mean;
            }
        }
        if self.blur > 0.0 && rng.random_bool(0.5) {
            let sigma = rng.random_range(0.0..self.blur).max(0.1);
            for channel in view.chunks_exact_mut(plane) {
                let buffer = ImageBuffer::<Luma<f32>, Vec<f32>>::from_raw(size, size, channel.to_vec()).expect("a full plane");
                channel.copy_from_slice(&image::imageops::blur(&buffer, sigma).into_raw());
            }
        }
        let sigma = if self.noise > 0.0 { rng.random_range(0.0..=self.noise) } else { 0.0 };
        for (c, channel) in view.chunks_exact_mut(plane).enumerate() {
            for v in channel {
                let noisy = if sigma > 0.0 { *v + sigma * standard_normal(rng) } else { *v };
                *v = (noisy.clamp(0.0, 1.0) - MEAN[c]) / STD[c];
            }
        }
    }
}

/// A standard normal deviate (Box–Muller): `rand` 0.9 itself has no normal distribution,
/// and one formula is not worth `rand_distr`.
fn standard_normal(rng: &mut ChaCha8Rng) -> f32 {
    let u: f32 = rng.random_range(f32::EPSILON..1.0);
    let v: f32 = rng.random();
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn example(size: u32) -> Example {
        let plane = (size * size) as usize;
        // Two views of a horizontal ramp, normalised as the loader would.
        let images = (0..2)
            .flat_map(|_| (0..3).flat_map(move |c| (0..plane).map(move |i| ((i % size as usize) as f32 / size as f32 - MEAN[c]) / STD[c])))
            .collect();
        Example {
            images,
            vertices: vec![0.1; 6],
            joints: vec![0.2; 6],
            rotation: vec![0.0; 18],
            translation: vec![0.0; 6],
            intrinsics: vec![1.0; 8],
            views: 2,
            size,
        }
    }

    #[test]
    fn the_identity_changes_nothing_and_ranges_change_only_pixels() {
        let original = example(16);
        let mut same = original.clone();
        Augmentation::default().apply(&mut same, &mut ChaCha8Rng::seed_from_u64(0));
        assert_eq!(same, original);

        let mut changed = original.clone();
        Augmentation::photometric().apply(&mut changed, &mut ChaCha8Rng::seed_from_u64(0));
        assert_ne!(changed.images, original.images);
        assert_eq!(Example { images: original.images.clone(), ..changed.clone() }, original, "only the pixels may change");
        // Intensities stay in [0, 1] after the round trip through the normalisation.
        let plane = 16 * 16;
        for (i, v) in changed.images.iter().enumerate() {
            let c = (i / plane) % 3;
            let intensity = v * STD[c] + MEAN[c];
            assert!((-1e-5..=1.0 + 1e-5).contains(&intensity), "pixel {i}: intensity {intensity}");
        }
        // The two views draw their own factors.
        assert_ne!(changed.images[..3 * plane], changed.images[3 * plane..]);
    }

    #[test]
    fn the_same_stream_gives_the_same_images() {
        let draw = |seed| {
            let mut e = example(16);
            Augmentation::photometric().apply(&mut e, &mut ChaCha8Rng::seed_from_u64(seed));
            e.images
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
    }

    #[test]
    fn gain_alone_scales_intensities() {
        let original = example(8);
        let mut brighter = original.clone();
        Augmentation { brightness: 0.5, ..Augmentation::default() }.apply(&mut brighter, &mut ChaCha8Rng::seed_from_u64(1));
        // One factor per view: the ratio of changed to original intensities is one number
        // wherever neither is clamped or zero.
        let plane = 64;
        let ratios: Vec<f32> = (0..3 * plane)
            .filter_map(|i| {
                let c = i / plane;
                let (a, b) = (original.images[i] * STD[c] + MEAN[c], brighter.images[i] * STD[c] + MEAN[c]);
                (a > 0.05 && b < 0.99).then_some(b / a)
            })
            .collect();
        assert!(ratios.len() > 50);
        assert!(ratios.iter().all(|r| (r - ratios[0]).abs() < 1e-3 && (0.5..=1.5).contains(r)), "{ratios:?}");
    }

    #[test]
    fn out_of_range_fields_are_named() {
        let error = Augmentation { saturation: 1.5, ..Augmentation::default() }.check().unwrap_err().to_string();
        assert!(error.contains("augment.saturation") && error.contains("1.5"), "{error}");
        assert!(Augmentation { blur: -1.0, ..Augmentation::default() }.check().is_err());
        assert!(Augmentation::photometric().check().is_ok());
    }
}
