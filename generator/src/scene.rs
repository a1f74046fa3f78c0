//! Scene parameters for the renderer, sampled in Rust so the Blender script
//! makes no random decisions.
//!
//! A sequence is one continuous take: one person (skin, sleeves) in one place
//! (environment map, its rotation and strength, camera white balance), so
//! these are drawn once per sequence from the stream `(seed, Scene, sequence)`
//! and repeated in every frame's labels ([`SceneParams`], a type of the labels record).

use dataset_spec::{Environment, SceneParams, Skin, Sleeve, WhiteBalance};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::random::{stream, Tag};

/// What the scene sampler draws from; part of the dataset's recorded config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// Environment map ids to draw from (e.g. the HDRI manifest's ids). Empty
    /// means none: the renderer's default world.
    pub hdris: Vec<String>,
    /// Probability that the arms wear sleeves rather than being bare.
    pub sleeve_probability: f64,
    /// Background plate ids to draw from; empty means the environment map is the background.
    pub plates: Vec<String>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig { hdris: Vec::new(), sleeve_probability: 0.5, plates: Vec::new() }
    }
}

/// Why a scene configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// `sleeve_probability` (the value given) is outside [0, 1] or not a number.
    #[error("scene config: sleeve_probability = {0}: expected a probability in [0, 1]")]
    SleeveProbability(f64),
    /// An environment map or plate id is empty or listed twice.
    #[error("scene config: {kind} id {id:?} is empty or repeated")]
    Id {
        /// Which list it is in: `hdri` or `plate`.
        kind: &'static str,
        /// The offending id, as the config lists it.
        id: String,
    },
}

impl SceneConfig {
    /// Checks that `sleeve_probability` is in [0, 1] and that the ids of each list are
    /// non-empty and distinct.
    pub fn validate(&self) -> Result<(), SceneError> {
        if !(0.0..=1.0).contains(&self.sleeve_probability) {
            return Err(SceneError::SleeveProbability(self.sleeve_probability));
        }
        for (kind, ids) in [("hdri", &self.hdris), ("plate", &self.plates)] {
            for (i, id) in ids.iter().enumerate() {
                if id.is_empty() || ids[..i].contains(id) {
                    return Err(SceneError::Id { kind, id: id.clone() });
                }
            }
        }
        Ok(())
    }

    /// The scene of `sequence`.
    pub fn sample(&self, seed: u64, sequence: u32) -> SceneParams {
        let mut rng = stream(seed, Tag::Scene, &[u64::from(sequence)]);
        let hdri = (!self.hdris.is_empty()).then(|| self.hdris[rng.random_range(0..self.hdris.len())].clone());
        let environment = Environment { hdri, rotation_deg: rng.random_range(0.0..360.0), strength: rng.random_range(0.5f64.ln()..2f64.ln()).exp() };
        let white_balance = WhiteBalance { temperature_k: rng.random_range(4000.0..8000.0), tint: rng.random_range(-0.1..0.1) };
        let mut skin = Skin {
            melanin: rng.random_range(0.0..1.0),
            haemoglobin: rng.random_range(0.0..1.0),
            roughness: rng.random_range(0.3..0.6),
            subsurface_scale: rng.random_range(0.5..1.5),
            pattern_offset_m: [0.0; 3],
        };
        let sleeve = rng.random_bool(self.sleeve_probability).then(|| Sleeve {
            cuff_from_wrist_m: rng.random_range(0.03..0.12),
            colour: std::array::from_fn(|_| rng.random_range(0.02..0.9)),
            roughness: rng.random_range(0.5..1.0),
        });
        // Drawn last so that adding it left every earlier value of a seed as it was.
        skin.pattern_offset_m = std::array::from_fn(|_| rng.random_range(0.0..10.0));
        let plate = (!self.plates.is_empty()).then(|| self.plates[rng.random_range(0..self.plates.len())].clone());
        SceneParams { environment, white_balance, skin, sleeve, plate }
    }
}
