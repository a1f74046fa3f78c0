//! Hand–hand collision: detect interpenetration of the two posed meshes and
//! measure how far apart they must be pushed.
//!
//! **Detection** follows [`handmesh::penetration`]: the hands interpenetrate
//! when a vertex of one lies inside the other's solid, its mesh with the
//! forearm cut capped by a fan from the loop's centroid (winding number ≥ 1).
//! A cheap prefilter runs first: bounding spheres of each bone's vertices
//! (centre and radius from the posed mesh, grown by [`SPHERE_MARGIN`]). Only
//! vertices of one hand inside an overlapping sphere of the other are tested,
//! and when no spheres overlap nothing else is built. A measurement computes
//! the spheres once and moves their centres with each shift, and looks for
//! candidates only among the vertices of clusters whose own sphere overlaps.
//!
//! The inside test is [`WindingGrid`] (one pass over the triangles to build, ≈ 10× cheaper
//! than [`handmesh::Solid`], which matters because touching hands are common). The tests
//! check the result with `handmesh`'s own penetration test.
//!
//! **Measurement** ([`separations`]) tells how far apart a frame's hands must
//! move to stop interpenetrating: for each of six fixed directions
//! ([`PUSH_AXES`]: sideways either way, up, down, back, forward; a forearm
//! lying along the line between the hands makes some of them long), the
//! smallest separation found by doubling from [`MIN_STEP`] and then bisecting
//! to [`RESOLUTION`], moving each hand rigidly by half of it. The solids are
//! built once, for the unmoved meshes, and the query points are shifted
//! instead. A shift along a coordinate axis moves each point along a line
//! parallel to it, so a search finds each tested vertex's crossings with that
//! line once, on a [`WindingGrid`] along the axis, and decides its later
//! rounds from those few crossings.
//!
//! Deciding the push frame by frame made the hands jump (the direction and
//! length changed from one frame to the next by up to 6 cm); [`super::contact`]
//! plans it over the whole sequence from these measurements instead.

use std::cell::OnceCell;

use handmesh::inside::WindingGrid;
use nalgebra::Vector3;

/// Added to every bone sphere's radius (m), so the spheres bound the skin
/// between the vertices and the solid just inside it.
pub const SPHERE_MARGIN: f64 = 0.01;
/// First separation tried (m).
pub const MIN_STEP: f64 = 0.002;
/// Bisection stops when the bracket is this narrow (m).
pub const RESOLUTION: f64 = 0.0005;
/// Separations beyond this (m) mean something else is wrong.
pub const MAX_SEPARATION: f64 = 1.0;

type V3 = Vector3<f64>;

/// Bounding spheres of the vertices of each bone (by largest skin weight).
#[derive(Clone, Debug, PartialEq)]
pub struct BoneClusters {
    /// Cluster of each vertex.
    cluster_of: Vec<u16>,
    /// The vertices of each cluster, in index order.
    members: Vec<Vec<u32>>,
}

impl BoneClusters {
    /// Clusters from the dominant bone of each vertex.
    pub fn new(dominant_bone: Vec<u16>) -> Self {
        let clusters = dominant_bone.iter().map(|&b| b as usize + 1).max().unwrap_or(0);
        let mut members = vec![Vec::new(); clusters];
        for (v, &c) in dominant_bone.iter().enumerate() {
            members[usize::from(c)].push(v as u32);
        }
        BoneClusters { cluster_of: dominant_bone, members }
    }

    /// `(centre, radius)` of every cluster for these vertices (`None` for a cluster without
    /// vertices), the radius grown by [`SPHERE_MARGIN`].
    fn spheres(&self, vertices: &[[f32; 3]]) -> Vec<Option<(V3, f64)>> {
        let mut sum = vec![(V3::zeros(), 0usize); self.members.len()];
        for (p, &c) in vertices.iter().zip(&self.cluster_of) {
            sum[c as usize].0 += point(p);
            sum[c as usize].1 += 1;
        }
        let centres: Vec<V3> = sum.iter().map(|(s, n)| if *n > 0 { s / *n as f64 } else { V3::repeat(f64::NAN) }).collect();
        let mut radius = vec![0f64; self.members.len()];
        for (p, &c) in vertices.iter().zip(&self.cluster_of) {
            radius[c as usize] = radius[c as usize].max((point(p) - centres[c as usize]).norm());
        }
        centres.into_iter().zip(radius).map(|(c, r)| c.x.is_finite().then_some((c, r + SPHERE_MARGIN))).collect()
    }
}

/// The direction hand `h` moves in for a shift: hand 0 along it, hand 1 against it.
fn side_sign(h: usize) -> f64 {
    if h == 0 {
        1.0
    } else {
        -1.0
    }
}

fn point(p: &[f32; 3]) -> V3 {
    V3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// One hand for collision handling.
pub struct CollisionHand<'a> {
    /// The posed mesh's vertices in the world frame (m).
    pub vertices: &'a [[f32; 3]],
    /// The mesh's triangles, as indices into `vertices`.
    pub triangles: &'a [[u32; 3]],
    /// The vertices grouped by bone, for the bounding-sphere prefilter.
    pub clusters: &'a BoneClusters,
    /// The mesh's boundary loops (the forearm cut), capped for the inside test.
    pub boundary_loops: &'a [Vec<u32>],
}

/// Why a frame's collision cannot be resolved.
#[derive(Debug, thiserror::Error)]
pub enum CollisionError {
    /// Some frame's hands still interpenetrate at [`MAX_SEPARATION`] along every one of
    /// [`PUSH_AXES`].
    #[error("the hands still interpenetrate when pushed MAX_SEPARATION (1 m) apart along any of the tried axes; the posed meshes are broken")]
    Unresolvable,
    /// The sequence's plan still left frames whose hands touch after this many rounds of
    /// checking and pushing further ([`super::contact::plan`]).
    #[error("the plan of the hands' pushes still left touching frames after {rounds} rounds of pushing them further apart (a bug in labels::contact; please report the seed and sequence)")]
    Unsettled {
        /// Rounds of checks made.
        rounds: usize,
    },
}

/// The bone spheres of both hands' unmoved meshes: a shift moves a sphere's centre and
/// nothing else, so one measurement computes them once for all its shifts.
struct Prefilter {
    spheres: [Vec<Option<(V3, f64)>>; 2],
}

impl Prefilter {
    fn new(hands: &[CollisionHand; 2]) -> Self {
        Prefilter { spheres: hands.each_ref().map(|hand| hand.clusters.spheres(hand.vertices)) }
    }

    /// Whether `test(h, v)` holds for some vertex `v` of a hand `h` that lies inside a sphere
    /// of the other hand when hand 0 is moved by `shift` and hand 1 by `−shift`, asking hand
    /// 0's vertices first, in cluster order, and stopping at the first that holds.
    ///
    /// A vertex lies inside its own cluster's sphere, so a sphere of the other hand can hold
    /// it only if the two spheres overlap: each cluster's vertices are tested against the
    /// spheres that overlap it, and clusters that overlap none are skipped.
    fn any_candidate(&self, hands: &[CollisionHand; 2], shift: V3, mut test: impl FnMut(usize, usize) -> bool) -> bool {
        // Relative to hand 1, hand 0 moves by twice the shift: the overlapping pairs are those
        // of the unmoved spheres with hand 0's moved so.
        let relative = shift * 2.0;
        let mut overlaps: [Vec<Vec<usize>>; 2] = [vec![Vec::new(); self.spheres[0].len()], vec![Vec::new(); self.spheres[1].len()]];
        for (i, a) in self.spheres[0].iter().enumerate() {
            for (j, b) in self.spheres[1].iter().enumerate() {
                if let (Some((ca, ra)), Some((cb, rb))) = (a, b) {
                    if (ca + relative - cb).norm() < ra + rb {
                        overlaps[0][i].push(j);
                        overlaps[1][j].push(i);
                    }
                }
            }
        }
        (0..2).any(|h| {
            // The other hand's spheres in hand h's unmoved frame.
            let offset = relative * side_sign(h);
            let other = &self.spheres[1 - h];
            hands[h].clusters.members.iter().zip(&overlaps[h]).filter(|(_, partners)| !partners.is_empty()).any(|(members, partners)| {
                let spheres: Vec<(V3, f64)> = partners.iter().filter_map(|&j| other[j]).map(|(c, r)| (c - offset, r * r)).collect();
                members.iter().map(|&v| v as usize).any(|v| {
                    let q = point(&hands[h].vertices[v]);
                    spheres.iter().any(|(c, r2)| (q - c).norm_squared() < *r2) && test(h, v)
                })
            })
        })
    }

    /// Whether any candidate vertex of one hand, moved by its shift, lies inside the other
    /// (unmoved) solid, found on `lines` (so the shift moves the vertices along their axis).
    fn penetrates<'m>(&self, hands: &[CollisionHand<'m>; 2], solids: &Solids<'m>, lines: &mut Lines, shift: V3) -> bool {
        // Hand h moves by sign·shift and the other by −sign·shift: relative to the other, 2·sign·shift.
        self.any_candidate(hands, shift, |h, v| lines.winding(hands, solids, h, v, point(&hands[h].vertices[v]) + shift * (2.0 * side_sign(h))) >= 1)
    }
}

/// The inside tests of both unmoved hands, one [`WindingGrid`] per hand and axis, each built
/// when a candidate first needs it: a measurement whose candidates all lie on one hand never
/// builds the other's, and one along a single axis builds only that axis's.
#[derive(Default)]
struct Solids<'m>([[OnceCell<WindingGrid<'m>>; 3]; 2]);

impl<'m> Solids<'m> {
    fn of(&self, hands: &[CollisionHand<'m>; 2], h: usize, axis: usize) -> &WindingGrid<'m> {
        self.0[h][axis].get_or_init(|| WindingGrid::new(axis, hands[h].vertices, hands[h].triangles, hands[h].boundary_loops))
    }
}

/// One search's inside tests: a search moves each vertex along one coordinate axis only, so
/// the crossings of the line through it with the other hand's surface, found the first time
/// the search tests it, decide every later test of it by a sum over a few crossings instead of
/// a walk through the grid's cell.
struct Lines {
    /// The axis (0 x, 1 y, 2 z) the search moves the hands along.
    axis: usize,
    /// Per hand and vertex, the range of its line's crossings in `crossings`; `None` until tested.
    range: [Vec<Option<(u32, u32)>>; 2],
    crossings: Vec<(f64, i32)>,
}

impl Lines {
    fn new(hands: &[CollisionHand; 2], axis: usize) -> Self {
        Lines { axis, range: hands.each_ref().map(|hand| vec![None; hand.vertices.len()]), crossings: Vec::new() }
    }

    /// The winding number of the other hand's surface around `q`, vertex `v` of hand `h`
    /// moved along the axis.
    fn winding<'m>(&mut self, hands: &[CollisionHand<'m>; 2], solids: &Solids<'m>, h: usize, v: usize, q: V3) -> i32 {
        let (start, end) = *self.range[h][v].get_or_insert_with(|| {
            let start = self.crossings.len() as u32;
            solids.of(hands, 1 - h, self.axis).crossings(q, |height, exit| self.crossings.push((height, exit)));
            (start, self.crossings.len() as u32)
        });
        WindingGrid::winding_on_line(&self.crossings[start as usize..end as usize], q[self.axis])
    }
}

/// The directions the hands may be pushed apart in, for hand 0 (the left; hand 1 moves the
/// opposite way): sideways (first apart, the usual way, then across), down, up, back and
/// forward, in the world frame (x right, y down, z forward). Fixed directions, so that a
/// push made of them over a sequence turns only when its parts change, smoothly.
pub const PUSH_AXES: [V3; 6] = [
    V3::new(-1.0, 0.0, 0.0),
    V3::new(1.0, 0.0, 0.0),
    V3::new(0.0, 1.0, 0.0),
    V3::new(0.0, -1.0, 0.0),
    V3::new(0.0, 0.0, -1.0),
    V3::new(0.0, 0.0, 1.0),
];

/// The separation each of [`PUSH_AXES`] needs, if the hands interpenetrate: the smallest
/// distance (to [`RESOLUTION`]) that clears them when each moves rigidly half of it along
/// the axis (hand 0 along it, hand 1 against it), or infinity where [`MAX_SEPARATION`] does
/// not. The solids are built once (and only when a candidate needs them), for the unmoved
/// meshes, and the query points are shifted instead, so each axis costs a few rounds of
/// inside tests.
pub fn separations(hands: &[CollisionHand; 2]) -> Option<[f64; 6]> {
    let prefilter = Prefilter::new(hands);
    let solids = Solids::default();
    // The unmoved hands are tested on lines along z, which the searches along z go on with;
    // the other axes' lines are made only for hands that touch (most frames' do not).
    let mut along_z = Lines::new(hands, 2);
    if !prefilter.penetrates(hands, &solids, &mut along_z, V3::zeros()) {
        return None;
    }
    let mut lines = [Lines::new(hands, 0), Lines::new(hands, 1), along_z];
    Some(std::array::from_fn(|a| {
        let (axis, direction) = (axis_of(a), PUSH_AXES[a]);
        smallest_clear(0.0, |d| prefilter.penetrates(hands, &solids, &mut lines[axis], direction * (0.5 * d))).unwrap_or(f64::INFINITY)
    }))
}

/// How much more separation along `PUSH_AXES[push_axis]` (for hand 0) the hands need once
/// hand 0 is moved by `shift` (and hand 1 by `−shift`): 0 where they are clear, else the
/// smallest that clears them (to [`RESOLUTION`]); `None` beyond [`MAX_SEPARATION`].
pub fn extra_separation(hands: &[CollisionHand; 2], shift: &V3, push_axis: usize) -> Option<f64> {
    let direction = PUSH_AXES[push_axis];
    let moved = |d: f64| shift + direction * (0.5 * d);
    let prefilter = Prefilter::new(hands);
    let solids = Solids::default();
    let mut lines = Lines::new(hands, axis_of(push_axis));
    if !prefilter.penetrates(hands, &solids, &mut lines, moved(0.0)) {
        return Some(0.0);
    }
    smallest_clear(0.0, |d| prefilter.penetrates(hands, &solids, &mut lines, moved(d)))
}

/// The coordinate axis (0 x, 1 y, 2 z) of `PUSH_AXES[push_axis]`. A shift along it leaves
/// the other two coordinates of every moved vertex exactly as they were (a product with 0 is
/// 0), so the vertex stays on its [`Lines`] line.
fn axis_of(push_axis: usize) -> usize {
    let direction = PUSH_AXES[push_axis];
    (0..3).find(|&i| direction[i] != 0.0).expect("push axes are coordinate axes")
}

/// The smallest separation above `from` (to [`RESOLUTION`]) at which `penetrates` is false,
/// searched by doubling a step from [`MIN_STEP`] and then bisecting, given that it is true at
/// `from`; `None` beyond [`MAX_SEPARATION`]. The value returned is always one that was tested clear.
fn smallest_clear(from: f64, mut penetrates: impl FnMut(f64) -> bool) -> Option<f64> {
    let (mut lo, mut step) = (from, MIN_STEP);
    let mut hi = from + step;
    while penetrates(hi) {
        if hi >= MAX_SEPARATION {
            return None;
        }
        lo = hi;
        step *= 2.0;
        hi = from + step;
    }
    while hi - lo > RESOLUTION {
        let mid = 0.5 * (lo + hi);
        if penetrates(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(hi)
}
