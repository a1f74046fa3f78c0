//! Each region's 3D point in the rig frame, triangulated from its attention masks' centres in
//! the views.
//!
//! The image-position channels say where a region lies in every view, but the depth in them
//! is a disparity of a few pixels (at 128 px and 40 cm about a tenth of the position
//! channels' range), and turning it into metres is the rig's geometry, which the network
//! would otherwise have to learn from a few hundred frames through weights that Adam moves by
//! about the learning rate a step. The rig is fixed, so the geometry is computed instead: every
//! mask centre is a ray from its camera, and the region's point is where the rays pass closest
//! (least squares over the views). The network receives it as three more channels of the
//! region feature, measured from the point the training mean mesh puts the region at, in units
//! of [`SCALE`] metres; what it makes of them is learnt.

use burn::prelude::*;
use nalgebra::{Matrix3, Vector3};

use crate::data::RigCameras;

/// The unit of the triangulated channels (metres): about the spread of a region's position
/// over a dataset, so the channels vary by about one.
pub const SCALE: f32 = 0.05;

/// The channels are clamped to this many [`SCALE`]s: rays of a region a view does not see
/// (whose mask centre is arbitrary) can pass closest anywhere, or nowhere.
const LIMIT: f32 = 10.0;

/// Rays of the rig's cameras and the regions' reference points.
#[derive(Module, Debug)]
pub struct Triangulation {
    /// Per view, `Mᵀ` with `M` the map from a mask centre `(u, v, 1)` (u, v in [−1, 1] over
    /// the whole image) to its ray direction in the rig frame, `[N, 3, 3]`.
    rays: Tensor<3>,
    /// Camera centres in the rig frame, `[N, 3]`.
    origins: Tensor<2>,
    /// Where the training mean mesh puts each region (the mean of the anchors its masks are
    /// trained on), `[1, R, 3]`.
    reference: Tensor<3>,
}

impl Triangulation {
    /// Rays of `rig` and the `reference` points of the regions `[1, R, 3]`.
    pub fn new(rig: &RigCameras, reference: Tensor<3>, device: &Device) -> Self {
        let mut rays = Vec::new();
        let mut origins = Vec::new();
        for camera in &rig.cameras {
            let r = Matrix3::from_fn(|i, j| camera.rotation[i][j]);
            let [fx, fy, cx, cy] = camera.intrinsics;
            // Image fraction (u + 1) / 2 → normalised camera coordinates (x / z, y / z, 1).
            let unproject = Matrix3::new(0.5 / fx, 0.0, (0.5 - cx) / fx, 0.0, 0.5 / fy, (0.5 - cy) / fy, 0.0, 0.0, 1.0);
            let m = r.transpose() * unproject;
            // nalgebra iterates column-major: M's columns are the rows of Mᵀ.
            rays.extend(m.iter().copied());
            let origin = -(r.transpose() * Vector3::from(camera.translation));
            origins.extend(origin.iter().copied());
        }
        let n = rig.cameras.len();
        Self {
            rays: Tensor::from_data(TensorData::new(rays, [n, 3, 3]), device),
            origins: Tensor::from_data(TensorData::new(origins, [n, 3]), device),
            reference,
        }
    }

    /// The triangulated channels of every region.
    ///
    /// # Shapes
    /// `centres`: `[B, R, 2N]` (u, v in each view, view after view) → `[B, R, 3]`
    pub fn forward(&self, centres: Tensor<3>) -> Tensor<3> {
        (self.points(centres) - self.reference.clone()).div_scalar(SCALE).clamp(-LIMIT, LIMIT)
    }

    /// Every region's point in the rig frame (metres), unclamped.
    ///
    /// # Shapes
    /// `centres`: `[B, R, 2N]` → `[B, R, 3]`
    pub fn points(&self, centres: Tensor<3>) -> Tensor<3> {
        let [b, r, uv] = centres.dims();
        let rows = b * r;
        let device = centres.device();
        let centres = centres.reshape([rows, uv]);
        let eye = Tensor::<2>::from_data(TensorData::new(Matrix3::<f32>::identity().iter().copied().collect::<Vec<_>>(), [1, 9]), &device);
        let mut normal = Tensor::<2>::zeros([rows, 9], &device); // Σ (I − d dᵀ), row-major
        let mut rhs = Tensor::<2>::zeros([rows, 3], &device); // Σ (I − d dᵀ) o
        for view in 0..uv / 2 {
            let h = Tensor::cat(vec![centres.clone().slice([0..rows, 2 * view..2 * view + 2]), Tensor::ones([rows, 1], &device)], 1);
            let d = h.matmul(self.rays.clone().slice([view..view + 1, 0..3, 0..3]).reshape([3, 3])); // [rows, 3]
            let d = d.clone() / d.square().sum_dim(1).sqrt();
            let outer = (d.clone().unsqueeze_dim::<3>(2) * d.clone().unsqueeze_dim::<3>(1)).reshape([rows, 9]);
            normal = normal + eye.clone() - outer;
            let o = self.origins.clone().slice([view..view + 1, 0..3]); // [1, 3]
            let along = (d.clone() * o.clone()).sum_dim(1);
            rhs = rhs + o - d * along;
        }
        solve_symmetric3(normal, rhs).reshape([b, r, 3])
    }
}

/// `A⁻¹ b` for positive semi-definite 3 × 3 systems, row by row (Cramer's rule: burn has no
/// batched solver). A near-singular system (parallel rays) gets a determinant floor; its
/// far-off answer is clamped by the caller.
///
/// # Shapes
/// `a`: `[M, 9]` row-major, `b`: `[M, 3]` → `[M, 3]`
fn solve_symmetric3(a: Tensor<2>, b: Tensor<2>) -> Tensor<2> {
    let m = a.dims()[0];
    let e = |i: usize| a.clone().slice([0..m, i..i + 1]);
    let bj = |j: usize| b.clone().slice([0..m, j..j + 1]);
    let minor = |p: usize, q: usize, r: usize, s: usize| e(p) * e(q) - e(r) * e(s);
    // Cofactors C_ij of A.
    let c = [
        [minor(4, 8, 5, 7), minor(5, 6, 3, 8), minor(3, 7, 4, 6)],
        [minor(2, 7, 1, 8), minor(0, 8, 2, 6), minor(1, 6, 0, 7)],
        [minor(1, 5, 2, 4), minor(2, 3, 0, 5), minor(0, 4, 1, 3)],
    ];
    let det = (e(0) * c[0][0].clone() + e(1) * c[0][1].clone() + e(2) * c[0][2].clone()).clamp_min(1e-9);
    // x_i = Σ_j (A⁻¹)_ij b_j, A⁻¹ = Cᵀ / det.
    let x = (0..3).map(|i| (c[0][i].clone() * bj(0) + c[1][i].clone() * bj(1) + c[2][i].clone() * bj(2)) / det.clone()).collect();
    Tensor::cat(x, 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::RigCamera;

    /// Two cameras 8 cm apart looking along +z (rig = first camera's frame shifted), f = 0.4
    /// of the image, principal points off-centre.
    fn stereo() -> RigCameras {
        let camera = |x: f32, rotation: [[f32; 3]; 3]| RigCamera { rotation, translation: [x, 0.01, -0.02], intrinsics: [0.4, 0.5, 0.45, 0.55] };
        let tilted = [[1.0, 0.0, 0.0], [0.0, 0.8, -0.6], [0.0, 0.6, 0.8]];
        RigCameras { cameras: vec![camera(0.04, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), camera(-0.04, tilted)] }
    }

    /// Where `point` (rig frame) lands in each view, as the masks' (u, v) in [−1, 1].
    fn centres(rig: &RigCameras, point: Vector3<f32>) -> Vec<f32> {
        rig.cameras
            .iter()
            .flat_map(|c| {
                let x = Matrix3::from_fn(|i, j| c.rotation[i][j]) * point + Vector3::from(c.translation);
                let [fx, fy, cx, cy] = c.intrinsics;
                [(fx * x.x / x.z + cx) * 2.0 - 1.0, (fy * x.y / x.z + cy) * 2.0 - 1.0]
            })
            .collect()
    }

    #[test]
    fn recovers_the_point_whose_projections_the_masks_centre_on() {
        let device = Device::default();
        let rig = stereo();
        let points = [Vector3::new(0.05, -0.1, 0.4), Vector3::new(-0.12, 0.03, 0.3), Vector3::new(0.0, 0.0, 0.55)];
        let reference = Tensor::<3>::from_data(TensorData::new(vec![0.0, 0.0, 0.4, 0.01, 0.0, 0.3, 0.0, -0.02, 0.5], [1, 3, 3]), &device);
        let tri = Triangulation::new(&rig, reference.clone(), &device);
        let uv: Vec<f32> = points.iter().flat_map(|p| centres(&rig, *p)).collect();
        let got = tri.forward(Tensor::from_data(TensorData::new(uv, [1, 3, 4]), &device));
        let expected = (Tensor::<3>::from_data(
            TensorData::new(points.iter().flat_map(|p| p.iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>(), [1, 3, 3]),
            &device,
        ) - reference)
            .div_scalar(SCALE);
        let err: f32 = (got - expected).abs().max().into_scalar();
        assert!(err < 1e-3, "triangulated within {err} × {SCALE} m");
    }

    #[test]
    fn rays_that_never_meet_stay_bounded() {
        let device = Device::default();
        let tri = Triangulation::new(&stereo(), Tensor::zeros([1, 1, 3], &device), &device);
        // Both centres on the same image point: the first camera looks straight, the second is
        // tilted, so the rays diverge; and a mask centre at a corner in both.
        for uv in [vec![0.0, 0.0, 0.0, 0.0], vec![1.0, 1.0, -1.0, -1.0]] {
            let got = tri.forward(Tensor::from_data(TensorData::new(uv, [1, 1, 4]), &device)).into_data().try_into_vec::<f32>().unwrap();
            assert!(got.iter().all(|v| v.is_finite() && v.abs() <= LIMIT), "{got:?}");
        }
    }
}
