//! Scene parameters for the renderer, sampled in Rust so the Blender script
//! makes no random decisions.
//!
//! A sequence is one continuous take: one person (skin, sleeves) in one place
//! (environment map, its rotation and strength, camera white balance), so
//! these are drawn once per sequence from the stream `(seed, Scene, sequence)`
//! and repeated in every frame's labels.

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
    #[error("scene config: sleeve_probability = {0}: expected a probability in [0, 1]")]
    SleeveProbability(f64),
    #[error("scene config: {kind} id {id:?} is empty or repeated")]
    Id { kind: &'static str, id: String },
}

impl SceneConfig {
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
}

/// Lighting from an environment map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Environment {
    /// Id from [`SceneConfig::hdris`], or `None` for the renderer's default world.
    pub hdri: Option<String>,
    /// Rotation of the map about the world's vertical axis, degrees in [0, 360).
    pub rotation_deg: f64,
    /// Multiplier of the map's radiance (log-uniform in [0.5, 2]).
    pub strength: f64,
}

/// Camera white balance: the scene light's colour temperature as the camera
/// was (mis)set for it, and a green–magenta tint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WhiteBalance {
    /// Kelvin, in [4000, 8000].
    pub temperature_k: f64,
    /// In [−0.1, 0.1]: negative toward magenta, positive toward green.
    pub tint: f64,
}

/// Skin appearance of both hands and arms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Skin {
    /// Melanin fraction in [0, 1] (0 very light, 1 very dark), the axis that
    /// spans human skin tones; the renderer maps it to albedo.
    pub melanin: f64,
    /// Haemoglobin (redness) in [0, 1].
    pub haemoglobin: f64,
    /// Specular roughness in [0.3, 0.6].
    pub roughness: f64,
    /// Subsurface scattering radius scale in [0.5, 1.5].
    pub subsurface_scale: f64,
    /// Where this person's skin pattern (blotches, pores) is taken from the
    /// renderer's noise field: an offset (m) in [0, 10)³ of the rest-pose coordinates.
    pub pattern_offset_m: [f64; 3],
}

/// Sleeves over the forearms, or bare arms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sleeve {
    /// Distance (m) from the wrist joint toward the elbow where the cuff ends, in [0.03, 0.12].
    pub cuff_from_wrist_m: f64,
    /// Linear RGB albedo of the fabric, each channel in [0.02, 0.9].
    pub colour: [f64; 3],
    /// Fabric roughness in [0.5, 1].
    pub roughness: f64,
}

/// Everything the renderer needs besides geometry and cameras.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    pub environment: Environment,
    pub white_balance: WhiteBalance,
    pub skin: Skin,
    /// `None` for bare forearms.
    pub sleeve: Option<Sleeve>,
    /// Id from [`SceneConfig::plates`] of the image behind the hands, or `None` (the
    /// environment map is the background).
    pub plate: Option<String>,
}

impl SceneParams {
    /// The scene of `sequence`.
    pub fn sample(config: &SceneConfig, seed: u64, sequence: u32) -> Self {
        let mut rng = stream(seed, Tag::Scene, &[u64::from(sequence)]);
        let hdri = (!config.hdris.is_empty()).then(|| config.hdris[rng.random_range(0..config.hdris.len())].clone());
        let environment = Environment { hdri, rotation_deg: rng.random_range(0.0..360.0), strength: rng.random_range(0.5f64.ln()..2f64.ln()).exp() };
        let white_balance = WhiteBalance { temperature_k: rng.random_range(4000.0..8000.0), tint: rng.random_range(-0.1..0.1) };
        let mut skin = Skin {
            melanin: rng.random_range(0.0..1.0),
            haemoglobin: rng.random_range(0.0..1.0),
            roughness: rng.random_range(0.3..0.6),
            subsurface_scale: rng.random_range(0.5..1.5),
            pattern_offset_m: [0.0; 3],
        };
        let sleeve = rng.random_bool(config.sleeve_probability).then(|| Sleeve {
            cuff_from_wrist_m: rng.random_range(0.03..0.12),
            colour: std::array::from_fn(|_| rng.random_range(0.02..0.9)),
            roughness: rng.random_range(0.5..1.0),
        });
        // Drawn last so that adding it left every earlier value of a seed as it was.
        skin.pattern_offset_m = std::array::from_fn(|_| rng.random_range(0.0..10.0));
        let plate = (!config.plates.is_empty()).then(|| config.plates[rng.random_range(0..config.plates.len())].clone());
        SceneParams { environment, white_balance, skin, sleeve, plate }
    }
}
