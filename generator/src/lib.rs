//! `synthgen`: the generator of the synthetic egocentric two-hand dataset.
//!
//! The stages, each a module with plain data types, in the order data flows:
//! [`assets`] (the skinned hand templates and linear blend skinning), then
//! poses, motion, camera rigs, scene sampling, rendering and sharding as they
//! land. The `synthgen` binary is a thin CLI over these modules.

pub mod assets;
pub mod dataset;
pub mod fsutil;
pub mod labels;
pub mod motion;
pub mod poses;
pub mod render;
pub mod rig;
pub mod scene;
