//! The wire format between synthgen and `blender_scripts/worker.py`, and the plain data it
//! carries.
//!
//! Every message, in both directions, is framed the same way:
//!
//! ```text
//! u32 little-endian header length | header JSON | payload (header.payload_bytes bytes)
//! ```
//!
//! The payload holds the buffers the header lists in `buffers` (`name`, numpy `dtype`,
//! `count`) back to back, little-endian, so vertex data travels as raw float32 and never as
//! JSON text. The worker writes [`MAGIC`] once before its first message; anything before it
//! is Blender's own start-up banner and is skipped.
//!
//! Messages to the worker: [`SceneSetup`] (once), [`FrameRequest`] (many), quit. Replies:
//! [`Reply`].

use std::io::{self, Read, Write};
use std::path::PathBuf;

use dataset_spec::RgbFormat;
use serde::{Deserialize, Serialize};

use super::camera::BlenderCamera;

/// Written by the worker before its first message.
pub const MAGIC: &[u8] = b"\x00SYNTHGEN-WORKER-1\n";
/// Bumped whenever a message changes shape; the worker reports its own in [`Hello`].
pub const PROTOCOL_VERSION: u32 = 8;
/// Largest reply header accepted; replies are small JSON objects.
const MAX_REPLY_BYTES: u32 = 16 << 20;

/// Where Cycles renders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "UPPERCASE")]
pub enum Device {
    /// The CPU, with [`RenderSettings::threads`] threads.
    Cpu,
    /// NVIDIA GPUs through CUDA.
    Cuda,
    /// NVIDIA RTX GPUs through OptiX (hardware ray tracing).
    Optix,
}

/// Cycles settings, applied once per worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderSettings {
    /// Maximum samples per pixel.
    pub samples: u32,
    /// Adaptive sampling noise threshold; `None` renders every pixel with `samples`.
    pub adaptive_threshold: Option<f64>,
    /// Samples before adaptive sampling may stop a pixel (0: Cycles' automatic choice).
    pub adaptive_min_samples: u32,
    /// Denoise with OpenImageDenoise.
    pub denoise: bool,
    /// Where Cycles renders; for a GPU type the worker fails at setup if Cycles finds no such
    /// device.
    pub device: Device,
    /// CPU threads of this worker; the pool splits the machine's threads between workers.
    pub threads: u32,
    /// Pixel filter width in pixels (Blackman-Harris), for the RGB image's anti-aliasing.
    /// The mask and depth are not filtered: in tests they match rays through pixel centres
    /// exactly at the default 1.5 as well as at Cycles' minimum 0.01.
    pub filter_width: f64,
    /// Maximum light bounces.
    pub max_bounces: u32,
    /// Camera clip start and end, metres; the start must lie below the nearest hand.
    pub clip: [f64; 2],
    /// OpenColorIO view transform of the RGB image ("AgX", "Filmic", "Standard").
    pub view_transform: String,
    /// The RGB encoding (the worker names it to Blender in upper case).
    pub image_format: RgbFormat,
    /// JPEG quality, 1–100 (ignored for PNG).
    pub jpeg_quality: u8,
    /// Greyscale images, like the tracking cameras of headsets: the sensor noise is drawn once
    /// per pixel on the scene's luminance, and the worker writes one channel.
    pub monochrome: bool,
    /// The shutter, in frames (above 0, at most 1), of the RGB image's motion blur: each
    /// mesh's motion relative to the cameras ([`FrameRequest::velocities`]) over that share
    /// of the frame interval, through Cycles' vector pass and the compositor's vector blur;
    /// `None` for sharp images. Depth and mask stay the frame's instant, which the labels
    /// describe.
    #[serde(default)]
    pub motion_blur: Option<f64>,
}

/// A render setting outside the range Cycles renders (or would silently clamp to).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("render setting {setting} = {value}: expected {expected}")]
pub struct InvalidSetting {
    /// The field of [`RenderSettings`] (the CLI flag of the same name).
    pub setting: &'static str,
    /// The rejected value, as text.
    pub value: String,
    /// The accepted range, in words, e.g. `0.01 to 10 pixels`.
    pub expected: &'static str,
}

impl RenderSettings {
    /// Cycles' largest sample count (`cycles.samples`' hard maximum, 2²⁴).
    pub const MAX_SAMPLES: u32 = 1 << 24;

    /// Rejects settings Cycles cannot use, naming the first such field. The ranges are
    /// Cycles' own (`filter_width` 0.01–10, `max_bounces` ≤ 1024), so nothing is clamped
    /// behind the caller's back.
    pub fn check(&self) -> Result<(), InvalidSetting> {
        let invalid = |setting, value: String, expected| Err(InvalidSetting { setting, value, expected });
        if !(1..=Self::MAX_SAMPLES).contains(&self.samples) {
            return invalid("samples", self.samples.to_string(), "1 to 16777216 samples per pixel");
        }
        if let Some(t) = self.adaptive_threshold.filter(|t| !(t.is_finite() && *t > 0.0 && *t <= 1.0)) {
            return invalid("adaptive_threshold", t.to_string(), "a noise threshold above 0 and at most 1 (or none)");
        }
        if self.adaptive_min_samples > self.samples {
            return invalid("adaptive_min_samples", self.adaptive_min_samples.to_string(), "at most samples (0: Cycles' choice)");
        }
        if self.threads == 0 {
            return invalid("threads", "0".into(), "at least 1");
        }
        if !(0.01..=10.0).contains(&self.filter_width) {
            return invalid("filter_width", self.filter_width.to_string(), "0.01 to 10 pixels");
        }
        if self.max_bounces > 1024 {
            return invalid("max_bounces", self.max_bounces.to_string(), "at most 1024");
        }
        let [start, end] = self.clip;
        if !(start.is_finite() && end.is_finite() && 0.0 < start && start < end) {
            return invalid("clip", format!("{:?}", self.clip), "0 < start < end, in metres");
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return invalid("jpeg_quality", self.jpeg_quality.to_string(), "1 to 100");
        }
        if let Some(s) = self.motion_blur.filter(|s| !(s.is_finite() && *s > 0.0 && *s <= 1.0)) {
            return invalid("motion_blur", s.to_string(), "a shutter above 0 and at most 1 frame (or none)");
        }
        Ok(())
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            samples: 64,
            adaptive_threshold: Some(0.02),
            adaptive_min_samples: 0,
            denoise: true,
            device: Device::Cpu,
            threads: 1,
            filter_width: 1.5,
            max_bounces: 8,
            clip: [0.005, 10_000.0],
            view_transform: "AgX".to_owned(),
            image_format: RgbFormat::Png,
            jpeg_quality: 90,
            monochrome: false,
            motion_blur: None,
        }
    }
}

/// One mesh of the scene (a hand), sent once: its topology, UVs and rest pose.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshSetup {
    /// Blender object name, e.g. `hand_left`.
    pub name: String,
    /// The mask value of this mesh's pixels (1 left hand, 2 right hand, 3 and 4 the arms, 5
    /// the torso).
    pub pass_index: u8,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// One UV per triangle corner (`3 × triangles`), so UV seams need no split vertices.
    pub corner_uvs: Vec<[f32; 2]>,
    /// Rest-pose positions, metres: the skin texture's coordinates, so that it moves with
    /// the skin.
    pub rest_positions: Vec<[f32; 3]>,
    /// The per-vertex values the skin material reads.
    pub regions: SurfaceRegions,
}

/// Per-vertex values of a hand's surface that the skin material reads (one per vertex each;
/// computed by [`super::regions`]). Weights are blended across triangles.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceRegions {
    /// The rest-pose distance (m) from the wrist joint toward the elbow along the forearm
    /// (negative on the hand): a sleeve covers the vertices beyond its cuff.
    pub arm: Vec<f32>,
    /// 1 on a fingernail, 0 elsewhere.
    pub nail: Vec<f32>,
    /// 1 on the palmar skin of the hand and digits, 0 on the back: its own tone.
    pub palm: Vec<f32>,
    /// Where the vertex lies along its digit, linear along each bone, each joint an integer:
    /// a finger's MCP 0, PIP 1, DIP 2 and tip 3, the thumb's MCP 1 and IP 2, the wrist −2.
    /// The worker draws flexion creases at integers and the lunula from it.
    pub digit: Vec<f32>,
    /// How strongly a flexion crease shows at the nearest integer of `digit`, 0–1 (palmar
    /// skin at the wrist and the digits' joints).
    pub crease: Vec<f32>,
    /// How red the skin is beyond its tone, 0–1: fingertips, knuckles, the palm.
    pub flush: Vec<f32>,
    /// Dorsal skin over a digit's joint, 0–1: where its fine transverse wrinkles show.
    pub knuckle: Vec<f32>,
    /// The palm's three major creases: thenar, proximal and distal.
    pub palm_lines: [PalmLine; 3],
}

/// One major crease of the palm, drawn by the worker where `distance + gap` is within the
/// skin's [`SkinParams::palm_line_width`] of 0.
#[derive(Debug, Clone, PartialEq)]
pub struct PalmLine {
    /// Signed distance (m), in the palm's plane, from the crease's curve. It is smooth, so
    /// across a triangle the linear blend of its vertices' values keeps the line sharp and
    /// curved where an interpolated weight would blur it.
    pub distance: Vec<f32>,
    /// How far (m) from being drawn the crease is: 0 where it runs at full width, growing
    /// toward its ends (so it tapers) and off the palmar skin.
    pub gap: Vec<f32>,
}

/// The mesh attribute names of [`SurfaceRegions::palm_lines`]: distance, then gap.
const PALM_LINE_ATTRIBUTES: [[&str; 2]; 3] = [["palm_line0", "palm_line0_gap"], ["palm_line1", "palm_line1_gap"], ["palm_line2", "palm_line2_gap"]];

impl SurfaceRegions {
    /// Each value with the name of the mesh attribute the worker stores it in.
    pub fn attributes(&self) -> Vec<(&'static str, &[f32])> {
        let mut attributes = vec![
            ("arm", &self.arm[..]),
            ("nail", &self.nail),
            ("palm", &self.palm),
            ("digit", &self.digit),
            ("crease", &self.crease),
            ("flush", &self.flush),
            ("knuckle", &self.knuckle),
        ];
        for (line, [distance, gap]) in self.palm_lines.iter().zip(PALM_LINE_ATTRIBUTES) {
            attributes.extend([(distance, &line.distance[..]), (gap, &line.gap[..])]);
        }
        attributes
    }

    /// The values of `vertices` vertices of plain skin: off the hand (`arm` 0, the wrist's distance),
    /// no nail, palm, crease, redness or wrinkles, every palm line a metre from being drawn.
    /// For a mesh that a garment covers wholly (the torso), whose skin never shows.
    pub fn plain(vertices: usize) -> SurfaceRegions {
        let zeros = vec![0.0; vertices];
        let line = || PalmLine { distance: zeros.clone(), gap: vec![1.0; vertices] };
        SurfaceRegions {
            arm: zeros.clone(),
            nail: zeros.clone(),
            palm: zeros.clone(),
            digit: zeros.clone(),
            crease: zeros.clone(),
            flush: zeros.clone(),
            knuckle: zeros.clone(),
            palm_lines: [line(), line(), line()],
        }
    }

    /// The values of `vertices`, in that order.
    pub fn select(&self, vertices: &[usize]) -> SurfaceRegions {
        let at = |values: &[f32]| vertices.iter().map(|&v| values[v]).collect();
        SurfaceRegions {
            arm: at(&self.arm),
            nail: at(&self.nail),
            palm: at(&self.palm),
            digit: at(&self.digit),
            crease: at(&self.crease),
            flush: at(&self.flush),
            knuckle: at(&self.knuckle),
            palm_lines: self.palm_lines.each_ref().map(|line| PalmLine { distance: at(&line.distance), gap: at(&line.gap) }),
        }
    }
}

/// One camera of the rig, sent once.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSetup {
    /// Blender object name; unique per scene.
    pub name: String,
    /// For panoramic (fisheye) cameras, whose Cycles depth pass is the ray length: the
    /// factor that turns it into depth along the camera's z axis, per output pixel. `None`
    /// for perspective cameras, whose depth pass already is z.
    pub z_from_ray: Option<ZFromRay>,
}

/// Per-pixel factors `z / ray length` of each pixel's viewing ray.
#[derive(Debug, Clone, PartialEq)]
pub struct ZFromRay {
    /// Columns of `factors`: the camera's image width in pixels.
    pub width: u32,
    /// Rows of `factors`: the camera's image height in pixels.
    pub height: u32,
    /// Row-major from the top-left pixel; 0 where the camera sees nothing.
    pub factors: Vec<f32>,
}

/// Everything a worker needs before its first frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneSetup {
    /// Cycles settings; [`super::pool::RenderPool::new`] replaces `threads` with its split.
    pub render: RenderSettings,
    /// Left hand first, then right.
    pub meshes: Vec<MeshSetup>,
    /// The rig's cameras, in its order; every [`FrameRequest::cameras`] follows this order.
    pub cameras: Vec<CameraSetup>,
}

/// Skin material parameters of one hand (sampled by synthgen, applied as they are).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkinParams {
    /// Skin tone, linear RGB albedo.
    pub base_color: [f32; 3],
    /// Colour of blotches (redder or darker patches), linear RGB.
    pub blotch_color: [f32; 3],
    /// How strongly blotches replace the tone, 0–1.
    pub blotch_strength: f32,
    /// Blotch noise frequency, per metre of rest-pose space.
    pub blotch_scale: f32,
    /// Pore noise frequency, per metre.
    pub pore_scale: f32,
    /// Bump strength of pores, creases and wrinkles, 0–1.
    pub pore_strength: f32,
    /// Offset of the noise in rest-pose space, metres: a different skin per sequence.
    pub noise_offset: [f32; 3],
    /// Principled BSDF roughness of the skin, 0–1.
    pub roughness: f32,
    /// Principled BSDF `Specular IOR Level` (0.5 is the physical default).
    pub specular_ior_level: f32,
    /// Principled BSDF index of refraction of the skin's surface.
    pub ior: f32,
    /// Principled BSDF `Subsurface Weight`, 0–1: the share of diffuse light that scatters
    /// beneath the surface.
    pub subsurface_weight: f32,
    /// Mean free path per RGB channel, multiplied by `subsurface_scale` (metres).
    pub subsurface_radius: [f32; 3],
    /// Principled BSDF `Subsurface Scale`, the factor on `subsurface_radius` (0.001 for a
    /// radius given in millimetres).
    pub subsurface_scale: f32,
    /// Optional albedo image, mapped through the mesh's UVs and multiplied with the tone.
    pub albedo_texture: Option<PathBuf>,
    /// Weight of the albedo image, 0–1.
    pub albedo_texture_weight: f32,
    /// Albedo of the palmar skin (linear RGB), where [`SurfaceRegions::palm`] is 1, before
    /// blotches and redness.
    pub palm_color: [f32; 3],
    /// Albedo of flushed skin (linear RGB), blended in by [`SurfaceRegions::flush`].
    pub flush_color: [f32; 3],
    /// Factor on the albedo (linear RGB) at the centre of a flexion crease.
    pub crease_color: [f32; 3],
    /// Half-width of a flexion crease, in [`SurfaceRegions::digit`] units (a phalanx is one).
    pub crease_width: f32,
    /// Bump depth of a crease, in units of the pores' noise.
    pub crease_depth: f32,
    /// Half-width (m) of the palm's major creases ([`SurfaceRegions::palm_lines`]).
    pub palm_line_width: f32,
    /// Dorsal wrinkles per [`SurfaceRegions::digit`] unit over the knuckles.
    pub wrinkle_frequency: f32,
    /// Bump depth of the dorsal wrinkles, in units of the pores' noise.
    pub wrinkle_depth: f32,
    /// Fingernail albedo (linear RGB) and roughness, where [`SurfaceRegions::nail`] is 1.
    pub nail_color: [f32; 3],
    /// Principled BSDF roughness of the fingernails, 0–1.
    pub nail_roughness: f32,
    /// Albedo of the lunula, the pale crescent at the nail's root (linear RGB).
    pub lunula_color: [f32; 3],
    /// Where the lunula fades into the nail toward the fingertip, in [`SurfaceRegions::digit`]
    /// units (the distal phalanx spans 2–3): all lunula before the first, none after the second.
    pub lunula_fade: [f32; 2],
    /// Fabric over the forearm, or bare skin.
    pub sleeve: Option<SleeveParams>,
}

/// A sleeve: fabric on every vertex whose [`SurfaceRegions::arm`] exceeds the cuff.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SleeveParams {
    /// Where the cuff ends, metres from the wrist joint toward the elbow.
    pub cuff_m: f32,
    /// Linear RGB albedo of the fabric.
    pub color: [f32; 3],
    /// Principled BSDF roughness of the fabric, 0–1.
    pub roughness: f32,
}

impl Default for SkinParams {
    /// A medium skin tone with mild variation, no albedo image: a neutral starting point for
    /// previews and tests (the scene sampler draws real values per sequence).
    fn default() -> Self {
        SkinParams {
            base_color: [0.55, 0.36, 0.27],
            blotch_color: [0.5, 0.25, 0.2],
            blotch_strength: 0.3,
            blotch_scale: 40.0,
            pore_scale: 1500.0,
            pore_strength: 0.05,
            noise_offset: [0.0; 3],
            roughness: 0.45,
            specular_ior_level: 0.5,
            ior: 1.4,
            subsurface_weight: 1.0,
            // Jensen et al.'s skin mean free paths in mm (red, green, blue), in metres.
            subsurface_radius: [3.67, 1.37, 0.68],
            subsurface_scale: 0.001,
            albedo_texture: None,
            albedo_texture_weight: 0.0,
            palm_color: [0.68, 0.47, 0.38],
            flush_color: [0.55, 0.27, 0.22],
            crease_color: [0.8, 0.7, 0.7],
            crease_width: 0.03,
            crease_depth: 0.5,
            palm_line_width: 0.0006,
            wrinkle_frequency: 12.0,
            wrinkle_depth: 0.3,
            nail_color: [0.75, 0.55, 0.5],
            nail_roughness: 0.25,
            lunula_color: [0.82, 0.72, 0.68],
            lunula_fade: super::regions::LUNULA_FADE,
            sleeve: None,
        }
    }
}

/// Lighting and colour of the whole frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldParams {
    /// The HDRI (`.hdr`/`.exr`) that lights the scene and forms the background, unless `sky`
    /// does; `None` only with a sky (the worker keeps the map it has).
    pub hdri: Option<PathBuf>,
    /// A physical sky that lights the scene and forms the background instead of the HDRI.
    pub sky: Option<SkyParams>,
    /// The ground plane under the sky (present with it): seen below the horizon, lit by the
    /// sky, in neither mask nor depth.
    pub ground: Option<GroundParams>,
    /// XYZ Euler rotation (radians) of the HDRI's direction lookup.
    pub rotation_euler: [f32; 3],
    /// Strength of the background shader: scales the HDRI's (or sky's) radiance, as light and
    /// as background (1: as stored in the file).
    pub strength: f32,
    /// White balance of the view transform, kelvin (6500 is neutral).
    pub white_balance_temperature: f32,
    /// Green–magenta white-balance tint (0 is neutral).
    pub white_balance_tint: f32,
    /// An image that camera rays see behind the hands instead of the environment map (which
    /// still lights the scene), cropped to fill each camera's frame; like the map, it passes
    /// through the view transform.
    pub plate: Option<PathBuf>,
}

/// Blender's Nishita sky texture: its node's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkyParams {
    /// Radians above the horizon.
    pub sun_elevation: f32,
    /// Metres above sea level.
    pub altitude: f32,
    /// Air, dust and ozone density relative to Earth's.
    pub air_density: f32,
    /// See `air_density`.
    pub dust_density: f32,
    /// See `air_density`.
    pub ozone_density: f32,
}

/// A level diffuse plane, Blender's z up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroundParams {
    /// Height of the plane in Blender's world (metres; negative, below the head).
    pub height: f32,
    /// Mean diffuse albedo, linear RGB.
    pub albedo: [f32; 3],
}

impl WorldParams {
    /// `hdri` unrotated at strength 1 with neutral white balance.
    pub fn neutral(hdri: PathBuf) -> WorldParams {
        WorldParams {
            hdri: Some(hdri),
            sky: None,
            ground: None,
            rotation_euler: [0.0; 3],
            strength: 1.0,
            white_balance_temperature: 6500.0,
            white_balance_tint: 0.0,
            plate: None,
        }
    }
}

/// The sensor of every camera of a frame: exposure and noise in scene-linear intensity,
/// applied by the compositor before the view transform (see [`dataset_spec::Sensor`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorParams {
    /// Factor on the rendered linear intensities (`2^exposure_ev`).
    pub exposure_gain: f32,
    /// Noise variance per unit of exposed intensity.
    pub shot_noise: f32,
    /// Noise variance independent of the intensity.
    pub read_noise: f32,
}

impl SensorParams {
    /// No exposure change and no noise.
    pub const IDEAL: SensorParams = SensorParams { exposure_gain: 1.0, shot_noise: 0.0, read_noise: 0.0 };
}

/// Where one camera's outputs go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputPaths {
    /// RGB image, PNG or JPEG per [`RenderSettings::image_format`].
    pub rgb: PathBuf,
    /// Depth along the camera's z axis in metres, single-channel float32 OpenEXR (channel
    /// `V`); 0 where the pixel sees no surface.
    pub depth: PathBuf,
    /// Instance mask, 8-bit grey PNG: 0 background, then each mesh's pass index.
    pub mask: PathBuf,
}

/// One camera's part of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Pose, resolution and camera data, from [`super::camera::blender_camera`].
    pub blender: BlenderCamera,
    /// Cycles seed for this camera's render (≤ `i32::MAX`).
    pub seed: u32,
    /// Seed of this camera's sensor noise image (NumPy's PCG64 in the worker).
    pub noise_seed: u32,
    /// Where the worker puts this camera's image, depth and mask.
    pub outputs: OutputPaths,
}

/// One frame: vertex positions of every mesh, then per camera a pose and output paths.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRequest {
    /// Identifies the frame in replies and errors.
    pub frame_id: u64,
    /// Per mesh of the setup, in its order: one position per vertex, metres, world frame.
    pub positions: Vec<Vec<[f32; 3]>>,
    /// With [`RenderSettings::motion_blur`], per mesh like `positions`: each vertex's
    /// velocity relative to the cameras, metres per frame, in the world frame; empty
    /// without motion blur.
    pub velocities: Vec<Vec<[f32; 3]>>,
    /// Per mesh of the setup, in its order.
    pub skins: Vec<SkinParams>,
    /// Environment map, its rotation and strength, white balance and plate, for every
    /// camera.
    pub world: WorldParams,
    /// Exposure and noise of every camera.
    pub sensor: SensorParams,
    /// Per camera of the setup, in its order.
    pub cameras: Vec<CameraFrame>,
}

/// The worker's greeting, sent once it has started.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Hello {
    /// The protocol version the worker script speaks; a worker whose version differs from
    /// [`PROTOCOL_VERSION`] is refused.
    pub protocol: u32,
    /// The worker's process id (`os.getpid()` in the script).
    pub pid: u32,
    /// `bpy.app.version_string`, e.g. `4.5.3 LTS`; it must start with
    /// [`super::provision::BLENDER_SERIES`].
    pub blender_version: String,
    /// Cycles devices this Blender can use, e.g. `{type: "CUDA", name: "NVIDIA H100"}`.
    pub devices: Vec<CyclesDevice>,
}

/// A Cycles compute device.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct CyclesDevice {
    /// Cycles' device type in upper case, e.g. `CPU`, `CUDA`, `OPTIX`.
    #[serde(rename = "type")]
    pub kind: String,
    /// The device's name as Cycles reports it, e.g. `NVIDIA H100`.
    pub name: String,
}

/// A reply from the worker.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Reply {
    /// The greeting, the first message after [`MAGIC`].
    Hello(Hello),
    /// The scene is built.
    Ready {
        /// Seconds the worker took to build the scene.
        setup_s: f64,
        /// The worker's resident memory once the scene is built, bytes (Linux only).
        rss_bytes: Option<u64>,
    },
    /// A frame is rendered and its files are in place.
    FrameDone(FrameDone),
    /// A Python exception; the traceback is also in the worker's log.
    Error {
        /// The exception's type and message, e.g. `ValueError: unknown message type 'x'`.
        message: String,
        /// The full Python traceback, as `traceback.format_exc()` writes it.
        traceback: String,
    },
}

/// What a worker reports about a rendered frame.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct FrameDone {
    /// The [`FrameRequest::frame_id`] this reply answers.
    pub frame_id: u64,
    /// Seconds of each camera's `render()` call (Cycles sync, sampling, compositing, saving).
    pub render_s: Vec<f64>,
    /// Seconds from the worker reading the frame to its reply (includes datablock updates).
    pub total_s: f64,
    /// The worker's resident memory after the frame, bytes (Linux only).
    pub rss_bytes: Option<u64>,
}

/// A raw little-endian buffer in a message payload.
struct Buffer {
    name: String,
    dtype: &'static str,
    count: usize,
    bytes: Vec<u8>,
}

impl Buffer {
    fn f32s<'a>(name: String, values: impl IntoIterator<Item = &'a f32>) -> Buffer {
        let bytes: Vec<u8> = values.into_iter().flat_map(|v| v.to_le_bytes()).collect();
        Buffer { name, dtype: "<f4", count: bytes.len() / 4, bytes }
    }

    fn u32s<'a>(name: String, values: impl IntoIterator<Item = &'a u32>) -> Buffer {
        let bytes: Vec<u8> = values.into_iter().flat_map(|v| v.to_le_bytes()).collect();
        Buffer { name, dtype: "<u4", count: bytes.len() / 4, bytes }
    }
}

/// Writes one framed message: `header` (a JSON object) plus `buffers` as its payload.
fn write_message(out: &mut impl Write, mut header: serde_json::Value, buffers: &[Buffer]) -> io::Result<()> {
    let specs: Vec<_> = buffers.iter().map(|b| serde_json::json!({ "name": b.name, "dtype": b.dtype, "count": b.count })).collect();
    let payload_bytes: usize = buffers.iter().map(|b| b.bytes.len()).sum();
    header["buffers"] = serde_json::Value::Array(specs);
    header["payload_bytes"] = payload_bytes.into();
    let body = serde_json::to_vec(&header).map_err(io::Error::other)?;
    let len = u32::try_from(body.len()).map_err(io::Error::other)?;
    out.write_all(&len.to_le_bytes())?;
    out.write_all(&body)?;
    for buffer in buffers {
        out.write_all(&buffer.bytes)?;
    }
    out.flush()
}

/// Sends the scene setup.
pub(crate) fn write_setup(out: &mut impl Write, setup: &SceneSetup) -> io::Result<()> {
    let mut buffers = Vec::new();
    for (i, mesh) in setup.meshes.iter().enumerate() {
        buffers.push(Buffer::u32s(format!("mesh{i}.triangles"), mesh.triangles.iter().flatten()));
        buffers.push(Buffer::f32s(format!("mesh{i}.uv"), mesh.corner_uvs.iter().flatten()));
        buffers.push(Buffer::f32s(format!("mesh{i}.rest"), mesh.rest_positions.iter().flatten()));
        for (name, values) in mesh.regions.attributes() {
            buffers.push(Buffer::f32s(format!("mesh{i}.{name}"), values));
        }
    }
    for (i, camera) in setup.cameras.iter().enumerate() {
        if let Some(z) = &camera.z_from_ray {
            buffers.push(Buffer::f32s(format!("camera{i}.z_from_ray"), &z.factors));
        }
    }
    let header = serde_json::json!({
        "type": "setup",
        "render": setup.render,
        "meshes": setup.meshes.iter().map(|m| serde_json::json!({
            "name": m.name,
            "pass_index": m.pass_index,
            "vertex_count": m.rest_positions.len(),
            "triangle_count": m.triangles.len(),
            "attributes": m.regions.attributes().iter().map(|(name, _)| name).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "cameras": setup.cameras.iter().map(|c| serde_json::json!({
            "name": c.name,
            "z_from_ray_size": c.z_from_ray.as_ref().map(|z| [z.width, z.height]),
        })).collect::<Vec<_>>(),
    });
    write_message(out, header, &buffers)
}

/// Sends one frame.
pub(crate) fn write_frame(out: &mut impl Write, frame: &FrameRequest) -> io::Result<()> {
    let positions = frame.positions.iter().enumerate().map(|(i, p)| Buffer::f32s(format!("mesh{i}.positions"), p.iter().flatten()));
    let velocities = frame.velocities.iter().enumerate().map(|(i, v)| Buffer::f32s(format!("mesh{i}.velocity"), v.iter().flatten()));
    let buffers: Vec<Buffer> = positions.chain(velocities).collect();
    let cameras: Vec<_> = frame
        .cameras
        .iter()
        .map(|c| {
            serde_json::json!({
                "blender": c.blender,
                "seed": c.seed,
                "noise_seed": c.noise_seed,
                "rgb": c.outputs.rgb,
                "depth": c.outputs.depth,
                "mask": c.outputs.mask,
            })
        })
        .collect();
    let header = serde_json::json!({
        "type": "frame",
        "frame_id": frame.frame_id,
        "skins": frame.skins,
        "world": frame.world,
        "sensor": frame.sensor,
        "cameras": cameras,
    });
    write_message(out, header, &buffers)
}

/// Asks the worker to exit.
pub(crate) fn write_quit(out: &mut impl Write) -> io::Result<()> {
    write_message(out, serde_json::json!({ "type": "quit" }), &[])
}

/// Skips everything up to and including [`MAGIC`]; false if the stream ended first.
pub(crate) fn skip_to_magic(input: &mut impl Read) -> io::Result<bool> {
    let mut matched = 0;
    let mut byte = [0u8; 1];
    while matched < MAGIC.len() {
        if input.read(&mut byte)? == 0 {
            return Ok(false);
        }
        matched = if byte[0] == MAGIC[matched] {
            matched + 1
        } else if byte[0] == MAGIC[0] {
            1
        } else {
            0
        };
    }
    Ok(true)
}

/// Reads one reply; `Ok(None)` when the stream ended cleanly between messages.
pub(crate) fn read_reply(input: &mut impl Read) -> io::Result<Option<Reply>> {
    let mut len = [0u8; 4];
    match input.read_exact(&mut len) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(e),
    }
    let len = u32::from_le_bytes(len);
    if len > MAX_REPLY_BYTES {
        return Err(io::Error::new(io::ErrorKind::InvalidData, format!("reply header of {len} bytes")));
    }
    let mut body = vec![0u8; len as usize];
    input.read_exact(&mut body)?;
    let reply = serde_json::from_slice(&body)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("{e} in reply {}", String::from_utf8_lossy(&body))))?;
    Ok(Some(reply))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magic_is_found_after_a_banner_that_starts_like_it() {
        let mut stream = b"Blender 4.5\n\x00SYN\x00SYNTHGEN-WORKER-1\nrest".to_vec();
        let mut reader = &stream[..];
        assert!(skip_to_magic(&mut reader).unwrap());
        assert_eq!(reader, b"rest");
        stream.truncate(10);
        assert!(!skip_to_magic(&mut &stream[..]).unwrap());
    }

    #[test]
    fn frame_message_frames_header_and_little_endian_payload() {
        let frame = FrameRequest {
            frame_id: 7,
            positions: vec![vec![[1.0, 2.0, 3.0]], vec![[4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]],
            velocities: vec![],
            skins: vec![],
            world: WorldParams::neutral("/h.exr".into()),
            sensor: SensorParams::IDEAL,
            cameras: vec![],
        };
        let mut bytes = Vec::new();
        write_frame(&mut bytes, &frame).unwrap();
        let len = u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
        let header: serde_json::Value = serde_json::from_slice(&bytes[4..4 + len]).unwrap();
        assert_eq!(header["payload_bytes"], 36);
        assert_eq!(header["buffers"][1]["name"], "mesh1.positions");
        assert_eq!(header["buffers"][1]["count"], 6);
        let payload = &bytes[4 + len..];
        assert_eq!(payload.len(), 36);
        assert_eq!(f32::from_le_bytes(payload[12..16].try_into().unwrap()), 4.0);
    }

    #[test]
    fn replies_parse_by_type() {
        let body = br#"{"type":"frame_done","frame_id":3,"render_s":[0.5],"total_s":0.6,"rss_bytes":null}"#;
        let mut message = (body.len() as u32).to_le_bytes().to_vec();
        message.extend_from_slice(body);
        let reply = read_reply(&mut &message[..]).unwrap().unwrap();
        assert!(matches!(reply, Reply::FrameDone(FrameDone { frame_id: 3, .. })));
        assert_eq!(read_reply(&mut &[][..]).unwrap(), None);
    }
}
