//! Triangle meshes of hands and the geometry that every stage shares.
//!
//! [`TriMesh`] is the plain data type: positions in metres and triangles as
//! vertex-index triples. [`Topology`] derives the edge structure of a mesh once
//! (boundary loops, manifoldness, orientation), which the asset baker, the
//! validators and the collision code all build on.

mod mesh;
mod topology;

pub use mesh::{weld_by_position, TriMesh};
pub use topology::{Topology, TopologyReport};
pub mod decimate;
pub mod subdivide;

// Collision: inside tests, penetration metrics and refinement (see `refine`).
pub mod arap;
pub mod inside;
pub mod metrics;
pub mod penetration;
pub mod refine;
pub mod separate;
pub mod shapes;
pub mod volume;

pub use inside::Solid;
pub use metrics::CollisionMetrics;
pub use refine::{refine, RefineConfig, RefineReport};
