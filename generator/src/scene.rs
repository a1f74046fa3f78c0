//! Scene parameters for the renderer, sampled in Rust so the Blender script
//! makes no random decisions.
//!
//! A sequence is one continuous take: one person (skin, sleeves) in one place
//! (environment map, its rotation and strength, camera white balance, exposure and sensor
//! noise), so
//! these are drawn once per sequence from the stream `(seed, Scene, sequence)`
//! and repeated in every frame's labels ([`SceneParams`], a type of the labels record).

use dataset_spec::{Environment, Ground, SceneParams, Sensor, Shirt, Skin, Sky, Sleeve, WhiteBalance};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::random::{stream, Tag};

/// The widest exposure half-range a config may ask for, in stops.
pub const MAX_EXPOSURE_EV: f64 = 4.0;
/// Range of the shot-noise variance per unit of linear intensity.
const SHOT_NOISE: (f64, f64) = (1e-4, 1.2e-2);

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
    /// Half-range (stops) of the per-sequence exposure offset, drawn uniformly in [−e, e].
    pub exposure_ev: f64,
    /// Whether the images carry sensor noise ([`Sensor`]).
    pub sensor_noise: bool,
    /// Probability that a sequence is outdoors under a procedural [`Sky`] instead of an
    /// environment map.
    pub sky_probability: f64,
    /// Skin albedo map ids to draw from ([`Skin::texture`]); empty means the procedural skin
    /// alone. Absent from configs written before it existed.
    #[serde(default)]
    pub skin_textures: Vec<String>,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            hdris: Vec::new(),
            sleeve_probability: 0.5,
            plates: Vec::new(),
            exposure_ev: 1.0,
            sensor_noise: true,
            sky_probability: 0.5,
            skin_textures: Vec::new(),
        }
    }
}

/// Why a scene configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A probability (its field and the value given) is outside [0, 1] or not a number.
    #[error("scene config: {field} = {value}: expected a probability in [0, 1]")]
    Probability {
        /// `sleeve_probability` or `sky_probability`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// `exposure_ev` (the value given) is negative, above [`MAX_EXPOSURE_EV`] or not a number.
    #[error("scene config: exposure_ev = {0}: expected a half-range of stops from 0 to {max}", max = MAX_EXPOSURE_EV)]
    ExposureRange(f64),
    /// An environment map, plate or skin texture id is empty or listed twice.
    #[error("scene config: {kind} id {id:?} is empty or repeated")]
    Id {
        /// Which list it is in: `hdri`, `plate` or `skin texture`.
        kind: &'static str,
        /// The offending id, as the config lists it.
        id: String,
    },
}

impl SceneConfig {
    /// Checks that the probabilities are in [0, 1], `exposure_ev` in [0, [`MAX_EXPOSURE_EV`]],
    /// and that the ids of each list are non-empty and distinct.
    pub fn validate(&self) -> Result<(), SceneError> {
        for (field, value) in [("sleeve_probability", self.sleeve_probability), ("sky_probability", self.sky_probability)] {
            if !(0.0..=1.0).contains(&value) {
                return Err(SceneError::Probability { field, value });
            }
        }
        if !(0.0..=MAX_EXPOSURE_EV).contains(&self.exposure_ev) {
            return Err(SceneError::ExposureRange(self.exposure_ev));
        }
        for (kind, ids) in [("hdri", &self.hdris), ("plate", &self.plates), ("skin texture", &self.skin_textures)] {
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
        let mut environment =
            Environment { hdri, sky: None, rotation_deg: rng.random_range(0.0..360.0), strength: rng.random_range(0.5f64.ln()..2f64.ln()).exp() };
        let white_balance = WhiteBalance { temperature_k: rng.random_range(4000.0..8000.0), tint: rng.random_range(-0.1..0.1) };
        let mut skin = Skin {
            melanin: rng.random_range(0.0..1.0),
            haemoglobin: rng.random_range(0.0..1.0),
            roughness: rng.random_range(0.3..0.6),
            subsurface_scale: rng.random_range(0.5..1.5),
            pattern_offset_m: [0.0; 3],
            texture: None,
        };
        let sleeve = rng.random_bool(self.sleeve_probability).then(|| {
            let cuff_from_wrist_m = rng.random_range(0.03..0.12);
            let Shirt { colour, roughness } = Self::sample_fabric(&mut rng);
            Sleeve { cuff_from_wrist_m, colour, roughness }
        });
        // Drawn last so that adding it left every earlier value of a seed as it was.
        skin.pattern_offset_m = std::array::from_fn(|_| rng.random_range(0.0..10.0));
        let plate = (!self.plates.is_empty()).then(|| self.plates[rng.random_range(0..self.plates.len())].clone());
        let sensor = self.sample_sensor(&mut rng);
        if rng.random_bool(self.sky_probability) {
            environment.sky = Some(Sky {
                sun_elevation_deg: rng.random_range(2.0..70.0),
                altitude_m: rng.random_range(0.0..2000.0),
                air: rng.random_range(0.5..2.0),
                dust: rng.random_range(0.0..5.0),
                ozone: rng.random_range(0.5..2.0),
                ground: Self::sample_ground(&mut rng),
            });
            environment.hdri = None;
        }
        // Last, and only when there are textures: a seed's scenes without them stay as they were.
        skin.texture = (!self.skin_textures.is_empty()).then(|| self.skin_textures[rng.random_range(0..self.skin_textures.len())].clone());
        // After everything else, so that no earlier value changed when the torso came.
        let shirt = Some(match &sleeve {
            Some(sleeve) => Shirt { colour: sleeve.colour, roughness: sleeve.roughness },
            None => Self::sample_fabric(&mut rng),
        });
        SceneParams { environment, white_balance, skin, sleeve, shirt, plate, sensor }
    }

    /// A garment's fabric (a sleeve's or a shirt's): its linear RGB albedo and roughness.
    fn sample_fabric(rng: &mut impl Rng) -> Shirt {
        Shirt { colour: std::array::from_fn(|_| rng.random_range(0.02..0.9)), roughness: rng.random_range(0.5..1.0) }
    }

    /// The ground under a sky: a grey log-uniform over asphalt's to dry sand's albedo
    /// (about 0.05 to 0.4), each channel tinted by up to ±15 %.
    fn sample_ground(rng: &mut impl Rng) -> Ground {
        let grey = rng.random_range(0.05f64.ln()..0.4f64.ln()).exp();
        Ground { depth_m: rng.random_range(1.2..1.8), albedo: std::array::from_fn(|_| grey * rng.random_range(0.85..1.15)) }
    }

    /// The exposure offset, and the raw-noise variances of Brooks et al. ("Unprocessing Images
    /// for Learned Raw Denoising", CVPR 2019): shot noise log-uniform over the range they
    /// measured on real sensors, read noise on their fitted line through it.
    fn sample_sensor(&self, rng: &mut impl Rng) -> Sensor {
        let exposure_ev = if self.exposure_ev > 0.0 { rng.random_range(-self.exposure_ev..=self.exposure_ev) } else { 0.0 };
        if !self.sensor_noise {
            return Sensor { exposure_ev, shot_noise: 0.0, read_noise: 0.0 };
        }
        let log_shot = rng.random_range(SHOT_NOISE.0.ln()..SHOT_NOISE.1.ln());
        let log_read = 2.18 * log_shot + 1.20 + 0.26 * rng.sample::<f64, _>(StandardNormal);
        Sensor { exposure_ev, shot_noise: log_shot.exp(), read_noise: log_read.exp() }
    }
}
