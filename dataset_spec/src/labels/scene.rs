//! [`SceneParams`]: what the renderer needs besides geometry and cameras. The generator draws
//! them once per sequence (one person in one place) and repeats them in every frame's labels,
//! so that Blender makes no random decisions and a reader knows every look of a frame.

use serde::{Deserialize, Serialize};

/// Everything the renderer needs besides geometry and cameras.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    /// The lighting.
    pub environment: Environment,
    /// The camera's white balance.
    pub white_balance: WhiteBalance,
    /// Skin of both hands and arms.
    pub skin: Skin,
    /// `None` for bare forearms.
    pub sleeve: Option<Sleeve>,
    /// The garment on the torso; `None` in datasets before version 8, which had no torso.
    #[serde(default)]
    pub shirt: Option<Shirt>,
    /// Id (from the config's `labels.scene.plates`) of the image behind the hands, or `None`
    /// (the environment map is the background).
    pub plate: Option<String>,
    /// The camera's exposure and sensor noise.
    pub sensor: Sensor,
}

/// Lighting from an environment map or a procedural sky.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Environment {
    /// Id from the config's `labels.scene.hdris`, or `None` for the renderer's default world
    /// or a [`Sky`].
    pub hdri: Option<String>,
    /// A physical sky instead of an environment map, or `None`.
    pub sky: Option<Sky>,
    /// Rotation of the map about the world's vertical axis, degrees in [0, 360).
    pub rotation_deg: f64,
    /// Multiplier of the map's radiance (log-uniform in [0.5, 2]).
    pub strength: f64,
}

/// What lights a scene and forms its background ([`Environment::lighting`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lighting<'a> {
    /// A physical sky.
    Sky(&'a Sky),
    /// The environment map of this id.
    Map(&'a str),
    /// Neither: the renderer's default world.
    DefaultWorld,
}

impl Environment {
    /// A sky where there is one, else the map, else the default world.
    pub fn lighting(&self) -> Lighting<'_> {
        match (&self.sky, &self.hdri) {
            (Some(sky), _) => Lighting::Sky(sky),
            (None, Some(id)) => Lighting::Map(id),
            (None, None) => Lighting::DefaultWorld,
        }
    }
}

/// A physical sky (single scattering in an atmosphere of air, dust and ozone, with the sun's
/// disc: Blender's Nishita model), outdoors at some hour, place and weather.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sky {
    /// Height of the sun above the horizon, degrees in [2, 70].
    pub sun_elevation_deg: f64,
    /// Altitude of the viewer above sea level, metres in [0, 2000].
    pub altitude_m: f64,
    /// Density of air molecules relative to Earth's (1), in [0.5, 2]: the sky's blue.
    pub air: f64,
    /// Density of dust and water droplets relative to Earth's (1), in [0, 5]: haze.
    pub dust: f64,
    /// Density of ozone relative to Earth's (1), in [0.5, 2]: the horizon's tint.
    pub ozone: f64,
    /// The ground the sky stands over (the sky has none: below its horizon it is black).
    pub ground: Ground,
}

/// A level diffuse ground under a [`Sky`], lit by it: what a person outdoors sees below the
/// horizon and what lights the hands from below.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Ground {
    /// How far below the head frame's origin at rest (along +y, down) the ground lies,
    /// metres in [1.2, 1.8] (seated to standing eye height).
    pub depth_m: f64,
    /// Mean diffuse albedo, linear RGB, each in [0.04, 0.46] (asphalt to dry sand), varied
    /// across the ground by the renderer's texture.
    pub albedo: [f64; 3],
}

/// Camera white balance: the scene light's colour temperature as the camera
/// was (mis)set for it, and a green–magenta tint.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WhiteBalance {
    /// Kelvin, in [4000, 8000].
    pub temperature_k: f64,
    /// In [−0.1, 0.1]: negative toward magenta, positive toward green.
    pub tint: f64,
}

/// Skin appearance of both hands and arms.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
    /// Id (from the config's `labels.scene.skin_textures`) of the albedo map multiplied
    /// into the skin through the template's UVs, or `None` for the procedural skin alone
    /// (and in labels of spec version 4 and older, which lack the field).
    #[serde(default)]
    pub texture: Option<String>,
}

/// Sleeves over the forearms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sleeve {
    /// Distance (m) from the wrist joint toward the elbow where the cuff ends, in [0.03, 0.12].
    pub cuff_from_wrist_m: f64,
    /// Linear RGB albedo of the fabric, each channel in [0.02, 0.9].
    pub colour: [f64; 3],
    /// Fabric roughness in [0.5, 1].
    pub roughness: f64,
}

/// The garment the torso wears: where the arms wear sleeves, the sleeves' own fabric (one
/// garment), else a shirt of its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shirt {
    /// Linear RGB albedo of the fabric, each channel in [0.02, 0.9].
    pub colour: [f64; 3],
    /// Fabric roughness in [0.5, 1].
    pub roughness: f64,
}

/// The camera's response to the light: an exposure offset and the sensor's signal-dependent
/// noise. The noise follows the Poissonian–Gaussian model of raw sensor data (Foi et al.,
/// "Practical Poissonian-Gaussian noise modeling and fitting for single-image raw-data", 2008):
/// a pixel of exposed linear intensity `x` gets noise of variance `shot · x + read`, before
/// the view transform, like a sensor's before its image processor.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Exposure offset in stops: linear intensities are multiplied by `2^exposure_ev`.
    pub exposure_ev: f64,
    /// Shot-noise variance per unit of linear intensity (0: none).
    pub shot_noise: f64,
    /// Read-noise variance, in squared linear intensity (0: none).
    pub read_noise: f64,
}
