//! `synthgen`: the generator of the synthetic egocentric two-hand dataset.
//!
//! The stages, each a module with plain data types, in the order data flows:
//! [`assets`] (the skinned hand templates and linear blend skinning), [`poses`]
//! (key poses and joint limits), [`motion`] (sequences), [`rig`] (cameras),
//! [`scene`] (appearance sampled per sequence), [`labels`] (everything a frame's
//! labels hold), [`render`] (Blender workers that make the pixels), [`dataset`]
//! (plans, resume, index, verify, split), and [`pipeline`], which runs labels,
//! pixels and shards together for `synthgen render`. The `synthgen` binary is a
//! thin CLI over these modules. [`random`] is where every random decision, Cycles' noise
//! seeds included, derives from the master seed.

pub mod assets;
pub mod body;
pub mod dataset;
pub mod download;
pub mod labels;
pub mod motion;
pub mod pipeline;
pub mod polyhaven;
pub mod poses;
pub mod preview;
pub mod random;
pub mod render;
pub mod rig;
pub mod scene;
