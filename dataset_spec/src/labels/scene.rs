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
    /// Id (from the config's `labels.scene.plates`) of the image behind the hands, or `None`
    /// (the environment map is the background).
    pub plate: Option<String>,
}

/// Lighting from an environment map.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Environment {
    /// Id from the config's `labels.scene.hdris`, or `None` for the renderer's default world.
    pub hdri: Option<String>,
    /// Rotation of the map about the world's vertical axis, degrees in [0, 360).
    pub rotation_deg: f64,
    /// Multiplier of the map's radiance (log-uniform in [0.5, 2]).
    pub strength: f64,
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
