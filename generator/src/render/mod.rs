//! Rendering: persistent headless Blender/Cycles workers that turn frame requests into pixels.
//!
//! All geometry is computed by synthgen; Blender only makes pixels. The pieces, in the order
//! they are used:
//!
//! - [`provision`]: finds Blender or installs it ([`Provisioner`] → [`Blender`]): the `bpy`
//!   4.5 module from PyPI in a private virtual environment, or an executable the user names.
//! - [`camera`]: the Cycles camera settings ([`camera::BlenderCamera`]) that render exactly
//!   the pixels of a rig camera at a pose, derived from the Cycles sources.
//! - [`protocol`]: the plain data a worker receives — a [`SceneSetup`] once (both hand
//!   meshes with triangles, corner UVs and rest positions; the rig's cameras;
//!   [`RenderSettings`]) and a [`FrameRequest`] per frame (vertex positions as raw float32,
//!   each camera's [`camera::BlenderCamera`], [`WorldParams`], [`SkinParams`], output
//!   paths) — and its length-prefixed framing over stdin/stdout.
//! - [`setup`]: builds that data from synthgen's own ([`MeshSetup::from_hand`],
//!   [`CameraSetup::for_camera`]), so the protocol depends on neither assets nor rigs.
//! - [`Worker`]: one Blender process running `blender_scripts/worker.py`, which builds the
//!   scene once and then updates its datablocks in place for every frame.
//! - [`RenderPool`]: several workers at once with the machine's threads split between them,
//!   each recycled after a bounded number of frames; a frame whose worker crashes is retried
//!   on a fresh worker, and after [`PoolConfig::max_attempts`] failures rendering stops with
//!   an error that names the worker's log.
//!
//! Per camera a frame yields an RGB image (PNG or JPEG), depth along the camera's z axis in
//! metres (float32 EXR) and an instance mask (8-bit PNG: 0 background, 1 left hand, 2 right
//! hand, 3 and 4 the left and right arm beyond the labelled forearm), all at the paths the
//! request names.

pub mod camera;
pub mod hdri;
pub mod look;
pub mod pool;
pub mod protocol;
pub mod provision;
pub mod regions;
pub mod setup;
pub mod worker;

pub use hdri::{HdriError, HdriLibrary};
pub use pool::{PoolConfig, PoolEvent, PoolSummary, RenderError, RenderPool, DEFAULT_REPLY_TIMEOUT};
pub use protocol::{
    CameraFrame, CameraSetup, Device, FrameDone, FrameRequest, GroundParams, InvalidSetting, MeshSetup, OutputPaths, PalmLine, RenderSettings,
    SceneSetup, SensorParams, SkinParams, SkyParams, SleeveParams, SurfaceRegions, WorldParams, ZFromRay,
};
pub use provision::{Blender, BlenderInfo, ProvisionError, Provisioner};
pub use worker::{Worker, WorkerError};

/// Mask value of the left hand's pixels (hand index 0).
pub const MASK_LEFT: u8 = 1;
/// Mask value of the right hand's pixels (hand index 1).
pub const MASK_RIGHT: u8 = 2;
/// Mask value of the left arm's pixels beyond the labelled forearm ([`crate::body`]).
pub const MASK_LEFT_ARM: u8 = 3;
/// Mask value of the right arm's pixels beyond the labelled forearm.
pub const MASK_RIGHT_ARM: u8 = 4;
/// Mask value of the torso's pixels ([`crate::body::Torso`]).
pub const MASK_TORSO: u8 = 5;
