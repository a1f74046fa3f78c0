//! From the scene parameters the labels record ([`dataset_spec::SceneParams`], physical
//! quantities drawn per sequence) to the material and world values the worker applies
//! ([`SkinParams`], [`WorldParams`], [`SensorParams`]). Kept in Rust so that Blender makes no decisions and the
//! mapping is tested without it.

use std::path::PathBuf;

use dataset_spec::{Environment, Sensor, Shirt, Skin, Sky, Sleeve, WhiteBalance};

use super::{GroundParams, SensorParams, SkinParams, SkyParams, SleeveParams, WorldParams};

/// Linear-RGB diffuse albedo of the lightest and darkest skin the melanin axis spans
/// (Fitzpatrick I and VI, from measured skin reflectance averaged over each channel's band;
/// Jacques 1998, Weyrich et al. 2006).
const ALBEDO_LIGHT: [f64; 3] = [0.80, 0.58, 0.46];
const ALBEDO_DARK: [f64; 3] = [0.060, 0.035, 0.025];
/// Linear-RGB albedo of a nail over its nail bed, before the skin tone shows through.
const NAIL_BED: [f32; 3] = [0.78, 0.56, 0.52];
/// How much full haemoglobin absorbs in green and blue (redder skin), as a factor.
const HAEMOGLOBIN_ABSORPTION: [f64; 3] = [0.0, 0.14, 0.10];
/// Melanin of palmar skin relative to the back of the hand: palmoplantar skin has a fifth of
/// the melanocyte density of other sites (Yamaguchi et al., J. Cell Biol. 165:275, 2004).
const PALM_MELANIN: f64 = 0.2;
/// Haemoglobin that flushed skin (fingertips, knuckles, palm) carries beyond the sequence's
/// level, on the scale of [`skin_albedo`] (chosen by eye, not from a measurement).
const FLUSH_HAEMOGLOBIN: f64 = 0.8;
/// Albedo of the lunula's white before the nail's own colour (linear RGB).
const LUNULA_WHITE: [f32; 3] = [0.9, 0.88, 0.85];

/// Skin albedo for a melanin fraction in [0, 1] and a haemoglobin level (1 the most of the
/// sequences' range; flushed skin goes beyond): geometric interpolation between the two ends
/// (melanin absorbs multiplicatively), then haemoglobin's green and blue absorption.
pub fn skin_albedo(melanin: f64, haemoglobin: f64) -> [f32; 3] {
    std::array::from_fn(|c| {
        let tone = ALBEDO_LIGHT[c].powf(1.0 - melanin) * ALBEDO_DARK[c].powf(melanin);
        (tone * (1.0 - HAEMOGLOBIN_ABSORPTION[c] * haemoglobin)) as f32
    })
}

/// The worker's skin material for one sequence's skin and sleeve, with the file of its
/// albedo map (if any) multiplied in at full weight.
pub fn skin_params(skin: &Skin, sleeve: Option<&Sleeve>, texture: Option<PathBuf>) -> SkinParams {
    let base = SkinParams::default();
    let base_color = skin_albedo(skin.melanin, skin.haemoglobin);
    let nail_color: [f32; 3] = std::array::from_fn(|c| 0.45 * base_color[c] + 0.55 * NAIL_BED[c]);
    SkinParams {
        base_color,
        // Blotches: the same skin with more blood and a little more melanin.
        blotch_color: skin_albedo((skin.melanin + 0.1).min(1.0), 1.0),
        blotch_strength: (0.15 + 0.25 * skin.haemoglobin) as f32,
        noise_offset: skin.pattern_offset_m.map(|x| x as f32),
        roughness: skin.roughness as f32,
        subsurface_scale: base.subsurface_scale * skin.subsurface_scale as f32,
        palm_color: skin_albedo(PALM_MELANIN * skin.melanin, skin.haemoglobin),
        flush_color: skin_albedo(skin.melanin, skin.haemoglobin + FLUSH_HAEMOGLOBIN),
        // The nail plate is translucent over the pink nail bed: the skin tone lifted toward pink-white.
        nail_color,
        lunula_color: std::array::from_fn(|c| 0.5 * nail_color[c] + 0.5 * LUNULA_WHITE[c]),
        sleeve: sleeve.map(|s| SleeveParams { cuff_m: s.cuff_from_wrist_m as f32, color: s.colour.map(|c| c as f32), roughness: s.roughness as f32 }),
        albedo_texture_weight: if texture.is_some() { 1.0 } else { 0.0 },
        albedo_texture: texture,
        ..base
    }
}

/// The worker's material for the torso: `skin` wholly covered by the sequence's shirt (a
/// sleeve whose cuff lies before every vertex: [`super::SurfaceRegions::plain`] puts them all
/// at `arm` 0).
pub fn shirt_params(skin: &SkinParams, shirt: &Shirt) -> SkinParams {
    let sleeve = SleeveParams { cuff_m: -1.0, color: shirt.colour.map(|c| c as f32), roughness: shirt.roughness as f32 };
    SkinParams { sleeve: Some(sleeve), ..skin.clone() }
}

/// Tint units of Blender's white balance per unit of [`WhiteBalance::tint`]: Blender's
/// slider spans ±150 for the strongest correction; ±0.1 maps to ±15, a mild cast.
const BLENDER_TINT_PER_UNIT: f64 = 150.0;

/// Background strength of a [`Sky`] at unit [`Environment::strength`]: Blender's Nishita sky is
/// in physical units, far brighter than a studio map as stored, so it is scaled to light the
/// hands about as brightly as the maps do (a render test measures the ratio).
pub const SKY_STRENGTH: f64 = 0.12;

/// The worker's world for one sequence's environment, lit by `hdri` or by its sky, with
/// `plate` (if any) behind the hands.
///
/// synthgen's world is the head frame at rest (x right, y down, z forward); the worker turns
/// it into Blender's z-up world (`BLENDER_FROM_WORLD` in `worker.py`: −90° about x, so world up,
/// −y, is +z, the environment texture's and the sky's up), so the lookup only spins the map
/// about its vertical by `rotation_deg`, and the sky's sun turns with it.
pub fn world_params(environment: &Environment, white_balance: &WhiteBalance, hdri: Option<PathBuf>, plate: Option<PathBuf>) -> WorldParams {
    let sky_scale = if environment.sky.is_some() { SKY_STRENGTH } else { 1.0 };
    WorldParams {
        hdri,
        sky: environment.sky.as_ref().map(sky_params),
        // World up is −y, Blender's +z: the ground `depth_m` down lies at z = −depth_m.
        ground: environment.sky.as_ref().map(|sky| GroundParams { height: -sky.ground.depth_m as f32, albedo: sky.ground.albedo.map(|a| a as f32) }),
        rotation_euler: [0.0, 0.0, environment.rotation_deg.to_radians() as f32],
        strength: (environment.strength * sky_scale) as f32,
        white_balance_temperature: white_balance.temperature_k as f32,
        white_balance_tint: (white_balance.tint * BLENDER_TINT_PER_UNIT) as f32,
        plate,
    }
}

fn sky_params(sky: &Sky) -> SkyParams {
    SkyParams {
        sun_elevation: sky.sun_elevation_deg.to_radians() as f32,
        altitude: sky.altitude_m as f32,
        air_density: sky.air as f32,
        dust_density: sky.dust as f32,
        ozone_density: sky.ozone as f32,
    }
}

/// The worker's sensor for one sequence's exposure and noise.
pub fn sensor_params(sensor: &Sensor) -> SensorParams {
    SensorParams { exposure_gain: sensor.exposure_ev.exp2() as f32, shot_noise: sensor.shot_noise as f32, read_noise: sensor.read_noise as f32 }
}

#[cfg(test)]
mod tests {
    use nalgebra::{Rotation3, Vector3};

    use super::*;

    #[test]
    fn melanin_darkens_and_haemoglobin_reddens() {
        let light = skin_albedo(0.0, 0.0);
        let dark = skin_albedo(1.0, 0.0);
        for c in 0..3 {
            assert!((f64::from(light[c]) - ALBEDO_LIGHT[c]).abs() < 1e-6);
            assert!((f64::from(dark[c]) - ALBEDO_DARK[c]).abs() < 1e-6);
        }
        let mid = skin_albedo(0.5, 0.0);
        assert!(mid.iter().zip(&light).zip(&dark).all(|((m, l), d)| m < l && m > d));
        let red = skin_albedo(0.5, 1.0);
        assert_eq!(red[0], mid[0]);
        assert!(red[1] < mid[1] && red[2] < mid[2]);
    }

    #[test]
    fn the_world_rotation_turns_up_to_blenders_up() {
        let env = Environment { hdri: None, sky: None, rotation_deg: 90.0, strength: 1.0 };
        let wb = WhiteBalance { temperature_k: 6500.0, tint: 0.0 };
        let w = world_params(&env, &wb, None, None);
        let [x, y, z] = w.rotation_euler.map(f64::from);
        // Blender's Euler XYZ: R = Rz · Ry · Rx, after the worker's turn of the world.
        let blender_from_world = Rotation3::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), z)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), y)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), x)
            * blender_from_world;
        let up = r * Vector3::new(0.0, -1.0, 0.0);
        assert!((up - Vector3::z()).norm() < 1e-6, "{up}");
        // Forward (+z) is horizontal in the map, turned by the rotation about the vertical.
        let forward = r * Vector3::z();
        assert!(forward.z.abs() < 1e-6 && (forward - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6, "{forward}");
    }
}
