//! Intersection volumes by voxelisation, as the paper measures them
//! (0.5 cm voxels), and at any finer size.
//!
//! A voxel counts when its centre is inside both solids (hand–hand), or is
//! covered twice by one surface (self-intersection: winding number ≥ 2, the
//! region that [`crate::penetration`]'s self-penetrating vertices bound).
//! The lattice is fixed in world coordinates (centres at `(k + ½)·size`), so
//! a volume does not depend on how a bounding box happens to fall.
//!
//! Winding numbers on the lattice come from scanlines: one ray per column of
//! voxels, whose sorted crossings give the winding number at every centre
//! along it at once. Each voxel gets the median of three scans, along x, y
//! and z, so a column that grazes an edge is outvoted.
//!
//! [`Occupancy`] keeps one solid's inside voxels, so that the volume it
//! shares with another under many trial translations (whole voxels, as the
//! lattice is fixed) is a count, without new rays: what the rigid separation
//! of [`crate::separate`] searches with.

use nalgebra::Vector3;

use crate::inside::Solid;

type V3 = Vector3<f64>;

/// A block of the world lattice of cubes of side `size` (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VoxelGrid {
    /// Lattice index of the first voxel along each axis.
    first: [i64; 3],
    dims: [usize; 3],
    size: f64,
}

impl VoxelGrid {
    /// The voxels whose centres lie in the box `[lo, hi]`; `None` when there
    /// are none (an empty box).
    pub fn covering(lo: V3, hi: V3, size: f64) -> Option<Self> {
        let mut first = [0i64; 3];
        let mut dims = [0usize; 3];
        for k in 0..3 {
            let a = (lo[k] / size - 0.5).ceil() as i64;
            let b = (hi[k] / size - 0.5).floor() as i64;
            if b < a {
                return None;
            }
            first[k] = a;
            dims[k] = (b - a + 1) as usize;
        }
        Some(Self { first, dims, size })
    }

    /// Number of voxels in the block.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    /// Whether the block has no voxels (never true of one made by
    /// [`covering`](Self::covering), which returns `None` instead).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Volume of one voxel (m³).
    pub fn voxel_volume(&self) -> f64 {
        self.size.powi(3)
    }

    /// World coordinate of the centres of the `i`-th voxel along `axis`.
    fn centre(&self, axis: usize, i: usize) -> f64 {
        (self.first[axis] + i as i64) as f64 * self.size + 0.5 * self.size
    }

    /// The centre of voxel `ijk`.
    fn point(&self, ijk: [usize; 3]) -> V3 {
        V3::from(std::array::from_fn(|k| self.centre(k, ijk[k])))
    }

    fn index(&self, ijk: [usize; 3]) -> usize {
        (ijk[2] * self.dims[1] + ijk[1]) * self.dims[0] + ijk[0]
    }

    /// The winding number of `solid` at every voxel centre, indexed x
    /// fastest: the median of the x, y and z scanline estimates.
    pub fn winding_field(&self, solid: &Solid) -> Vec<i32> {
        let [x, y, z] = [0, 1, 2].map(|axis| self.scan(solid, axis));
        (0..self.len()).map(|i| x[i].min(y[i]).max(x[i].max(y[i]).min(z[i]))).collect()
    }

    /// Winding numbers from rays along `axis`, one per column of voxels,
    /// started below the solid so that they start outside it.
    fn scan(&self, solid: &Solid, axis: usize) -> Vec<i32> {
        let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
        let start = solid.bounds().0[axis] - self.size;
        let mut dir = V3::zeros();
        dir[axis] = 1.0;
        let mut out = vec![0; self.len()];
        let mut hits: Vec<(f64, bool)> = Vec::new();
        for i1 in 0..self.dims[a1] {
            for i2 in 0..self.dims[a2] {
                let mut origin = V3::zeros();
                origin[a1] = self.centre(a1, i1);
                origin[a2] = self.centre(a2, i2);
                origin[axis] = start;
                hits.clear();
                solid.for_each_crossing(origin, dir, |_| false, |t, exit| hits.push((t, exit)));
                hits.sort_by(|a, b| a.0.total_cmp(&b.0));
                let (mut w, mut next) = (0, 0);
                for i in 0..self.dims[axis] {
                    let t = self.centre(axis, i) - start;
                    while next < hits.len() && hits[next].0 < t {
                        w += if hits[next].1 { -1 } else { 1 };
                        next += 1;
                    }
                    let mut ijk = [0; 3];
                    ijk[axis] = i;
                    ijk[a1] = i1;
                    ijk[a2] = i2;
                    out[self.index(ijk)] = w;
                }
            }
        }
        out
    }
}

/// Volume (m³) of the region that `solid`'s surface covers at least twice,
/// from voxels of side `size` (m).
pub fn self_intersection_volume(solid: &Solid, size: f64) -> f64 {
    let (lo, hi) = solid.bounds();
    VoxelGrid::covering(lo, hi, size).map_or(0.0, |grid| grid.winding_field(solid).iter().filter(|&&w| w >= 2).count() as f64 * grid.voxel_volume())
}

/// Volume (m³) inside both `a` and `b`, from voxels of side `size` (m).
pub fn intersection_volume(a: &Solid, b: &Solid, size: f64) -> f64 {
    let ((alo, ahi), (blo, bhi)) = (a.bounds(), b.bounds());
    VoxelGrid::covering(alo.sup(&blo), ahi.inf(&bhi), size).map_or(0.0, |grid| {
        let (wa, wb) = (grid.winding_field(a), grid.winding_field(b));
        wa.iter().zip(&wb).filter(|(&x, &y)| x >= 1 && y >= 1).count() as f64 * grid.voxel_volume()
    })
}

/// The voxel centres inside one solid (winding number ≥ 1), on the world lattice.
#[derive(Clone, Debug)]
pub struct Occupancy {
    grid: VoxelGrid,
    /// Per voxel of `grid`, x fastest.
    inside: Vec<bool>,
}

impl Occupancy {
    /// The inside voxels of side `size` (m) of `solid`; `None` when its box holds no voxel centre.
    pub fn of(solid: &Solid, size: f64) -> Option<Self> {
        let (lo, hi) = solid.bounds();
        let grid = VoxelGrid::covering(lo, hi, size)?;
        let inside = grid.winding_field(solid).iter().map(|&w| w >= 1).collect();
        Some(Self { grid, inside })
    }

    /// Side of a voxel (m).
    pub fn voxel_size(&self) -> f64 {
        self.grid.size
    }

    /// Volume (m³) inside `self` and inside `other` moved by `shift` voxels (same voxel size).
    pub fn shared_volume(&self, other: &Occupancy, shift: [i64; 3]) -> f64 {
        let mut count = 0usize;
        self.for_each_shared(other, shift, |_| count += 1);
        count as f64 * self.grid.voxel_volume()
    }

    /// The centres of the voxels inside both (no shift): the shared region.
    pub fn shared_centres(&self, other: &Occupancy) -> Vec<V3> {
        let mut out = Vec::new();
        self.for_each_shared(other, [0; 3], |ijk| out.push(self.grid.point(ijk)));
        out
    }

    /// The centres of the voxels inside.
    pub fn centres(&self) -> impl Iterator<Item = V3> + '_ {
        let [nx, ny, _] = self.grid.dims;
        self.inside.iter().enumerate().filter(|(_, &b)| b).map(move |(i, _)| self.grid.point([i % nx, (i / nx) % ny, i / (nx * ny)]))
    }

    /// Calls `f` with the index in `self`'s grid of every voxel inside both.
    fn for_each_shared(&self, other: &Occupancy, shift: [i64; 3], mut f: impl FnMut([usize; 3])) {
        debug_assert_eq!(self.grid.size, other.grid.size, "occupancies of different voxel sizes");
        // Lattice index range (half open) covered by both, `other` moved by `shift`.
        let mut range = [(0i64, 0i64); 3];
        for k in 0..3 {
            let lo = self.grid.first[k].max(other.grid.first[k] + shift[k]);
            let hi = (self.grid.first[k] + self.grid.dims[k] as i64).min(other.grid.first[k] + shift[k] + other.grid.dims[k] as i64);
            if hi <= lo {
                return;
            }
            range[k] = (lo, hi);
        }
        let local = |g: &VoxelGrid, l: [i64; 3], s: [i64; 3]| g.index(std::array::from_fn(|k| (l[k] - s[k] - g.first[k]) as usize));
        let width = (range[0].1 - range[0].0) as usize;
        for z in range[2].0..range[2].1 {
            for y in range[1].0..range[1].1 {
                let start = [range[0].0, y, z];
                let (i, j) = (local(&self.grid, start, [0; 3]), local(&other.grid, start, shift));
                for (x, (&a, &b)) in self.inside[i..i + width].iter().zip(&other.inside[j..j + width]).enumerate() {
                    if a && b {
                        f([(start[0] - self.grid.first[0]) as usize + x, (y - self.grid.first[1]) as usize, (z - self.grid.first[2]) as usize]);
                    }
                }
            }
        }
    }
}
