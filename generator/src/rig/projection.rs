//! Projection and unprojection for every camera model, in one place.
//!
//! Labels, tests, the renderer check and the model's 2D loss use these functions (or, for
//! tensors, exactly these formulas), so a pixel means the same thing everywhere.
//!
//! Points are in the camera frame (OpenCV: x right, y down, z forward); pixels use the OpenCV
//! convention (origin at the centre of the top-left pixel). With `(fx, fy, cx, cy)` from
//! [`Intrinsics`]:
//!
//! **Pinhole.** For `p = (x, y, z)` with `z > 0`:
//! `u = fx·x/z + cx`, `v = fy·y/z + cy`.
//! Unprojection: `d = normalize((u − cx)/fx, (v − cy)/fy, 1)`.
//!
//! **Equidistant fisheye.** With `ρ = √(x² + y²)` and `θ = atan2(ρ, z) ∈ [0, π]` (the angle
//! from the optical axis), the point is seen when `θ ≤ θmax = fov_max/2` and
//! `u = cx + fx·θ·x/ρ`, `v = cy + fy·θ·y/ρ` (the principal point when `ρ = 0`), i.e. the
//! normalised radius `√(((u−cx)/fx)² + ((v−cy)/fy)²)` equals θ: r = f·θ.
//! Unprojection: `m = ((u − cx)/fx, (v − cy)/fy)`, `θ = |m|` (no ray when `θ > θmax`),
//! `d = (sin θ · m/θ, cos θ)`.
//! This is the mapping of Cycles' `fisheye_equidistant_to_direction`; see [`crate::render::camera`]
//! for the derivation and the settings that make Blender render it.

use nalgebra::{Point2, Point3, Unit, Vector3};

use super::{Camera, CameraModel, Intrinsics};

/// The pixel where a point in the camera frame appears, or `None` when the model has no
/// image of it: behind (or on the plane of) a pinhole camera, outside a fisheye's image
/// circle, or at the camera centre.
///
/// A returned pixel may still lie outside the image rectangle; check it with
/// [`Intrinsics::contains`] (labels keep such projections and mark them not visible).
pub fn project(camera: &Camera, point: &Point3<f64>) -> Option<Point2<f64>> {
    let k = &camera.intrinsics;
    match camera.model {
        CameraModel::Pinhole => {
            if point.z <= 0.0 {
                return None;
            }
            Some(Point2::new(k.fx * point.x / point.z + k.cx, k.fy * point.y / point.z + k.cy))
        }
        CameraModel::FisheyeEquidistant { fov_max_deg } => {
            let rho = point.x.hypot(point.y);
            if rho == 0.0 {
                // On the optical axis: in front it is the principal point; behind (θ = π) every
                // point of the circle θ = π is its image, so there is no single pixel.
                return (point.z > 0.0).then_some(Point2::new(k.cx, k.cy));
            }
            let theta = rho.atan2(point.z);
            if theta > 0.5 * fov_max_deg.to_radians() {
                return None;
            }
            let s = theta / rho;
            Some(Point2::new(k.cx + k.fx * s * point.x, k.cy + k.fy * s * point.y))
        }
    }
}

/// The unit ray (camera frame) of the points that appear at a pixel, or `None` for a fisheye
/// pixel outside the image circle (Cycles renders nothing there).
pub fn unproject(camera: &Camera, pixel: &Point2<f64>) -> Option<Unit<Vector3<f64>>> {
    let k = &camera.intrinsics;
    let mx = (pixel.x - k.cx) / k.fx;
    let my = (pixel.y - k.cy) / k.fy;
    match camera.model {
        CameraModel::Pinhole => Some(Unit::new_normalize(Vector3::new(mx, my, 1.0))),
        CameraModel::FisheyeEquidistant { fov_max_deg } => {
            let theta = mx.hypot(my);
            if theta > 0.5 * fov_max_deg.to_radians() {
                return None;
            }
            if theta == 0.0 {
                return Some(Vector3::z_axis());
            }
            let s = theta.sin() / theta;
            Some(Unit::new_normalize(Vector3::new(s * mx, s * my, theta.cos())))
        }
    }
}

/// The angles (radians) the image spans horizontally and vertically through the principal
/// point, from outer pixel edge to outer pixel edge; for a fisheye, clipped to its image
/// circle.
pub fn field_of_view(camera: &Camera) -> (f64, f64) {
    let k: &Intrinsics = &camera.intrinsics;
    // Normalised distances from the principal point to the two image edges of one axis.
    let spans = |c: f64, size: u32, f: f64| ((c + 0.5) / f, (f64::from(size) - 0.5 - c) / f);
    let extent = |(a, b): (f64, f64)| match camera.model {
        CameraModel::Pinhole => a.atan() + b.atan(),
        CameraModel::FisheyeEquidistant { fov_max_deg } => {
            let half = 0.5 * fov_max_deg.to_radians();
            a.min(half) + b.min(half)
        }
    };
    (extent(spans(k.cx, k.width, k.fx)), extent(spans(k.cy, k.height, k.fy)))
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use nalgebra::{Isometry3, Point2, Point3, Vector3};

    use super::*;
    use crate::rig::{Camera, CameraModel, Intrinsics};

    fn camera(model: CameraModel, intrinsics: Intrinsics) -> Camera {
        Camera { name: "test".into(), model, intrinsics, rig_from_camera: Isometry3::identity() }
    }

    fn pinhole() -> Camera {
        camera(CameraModel::Pinhole, Intrinsics { fx: 300.0, fy: 320.0, cx: 310.2, cy: 250.7, width: 640, height: 480 })
    }

    fn fisheye() -> Camera {
        camera(
            CameraModel::FisheyeEquidistant { fov_max_deg: 190.0 },
            Intrinsics { fx: 200.0, fy: 210.0, cx: 330.0, cy: 300.5, width: 640, height: 640 },
        )
    }

    /// Directions on a grid of angles from the optical axis (up to `max_theta`) and azimuths,
    /// each with a depth that varies along the grid.
    fn grid_rays(max_theta: f64) -> impl Iterator<Item = (Vector3<f64>, f64)> {
        (0..=40).flat_map(move |i| {
            let theta = max_theta * f64::from(i) / 40.0;
            (0..48).map(move |j| {
                let phi = 2.0 * PI * f64::from(j) / 48.0 - PI;
                let depth = 0.05 + 0.1 * f64::from((i * 48 + j) % 37);
                (Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()), depth)
            })
        })
    }

    #[test]
    fn point_on_the_optical_axis_projects_to_the_principal_point() {
        for cam in [pinhole(), fisheye()] {
            let px = project(&cam, &Point3::new(0.0, 0.0, 0.73)).unwrap();
            assert_eq!((px.x, px.y), (cam.intrinsics.cx, cam.intrinsics.cy), "{:?}", cam.model);
            assert_eq!(unproject(&cam, &px).unwrap().into_inner(), Vector3::z(), "{:?}", cam.model);
        }
    }

    #[test]
    fn pinhole_matches_hand_computed_points() {
        let cam = pinhole();
        // (0.1, -0.2, 0.5): u = 300·0.2 + 310.2 = 370.2, v = 320·(−0.4) + 250.7 = 122.7.
        let px = project(&cam, &Point3::new(0.1, -0.2, 0.5)).unwrap();
        assert!((px.x - 370.2).abs() < 1e-12 && (px.y - 122.7).abs() < 1e-12, "{px}");
        // Scaling the point along its ray does not move its pixel.
        let far = project(&cam, &Point3::new(0.4, -0.8, 2.0)).unwrap();
        assert!((far - px).norm() < 1e-12);
        assert_eq!(project(&cam, &Point3::new(0.1, 0.1, -0.5)), None, "behind the camera");
        assert_eq!(project(&cam, &Point3::new(0.1, 0.1, 0.0)), None, "on the camera plane");
    }

    #[test]
    fn fisheye_radius_is_focal_length_times_angle() {
        let cam = fisheye();
        let k = cam.intrinsics;
        for theta_deg in [1.0_f64, 30.0, 60.0, 89.0, 90.0, 95.0] {
            let theta = theta_deg.to_radians();
            // Along +x: u − cx = fx·θ; along +y: v − cy = fy·θ.
            let px = project(&cam, &Point3::new(theta.sin(), 0.0, theta.cos()).map(|c| 2.0 * c)).unwrap();
            assert!((px.x - k.cx - k.fx * theta).abs() < 1e-9 && (px.y - k.cy).abs() < 1e-9, "θ={theta_deg}: {px}");
            let py = project(&cam, &Point3::new(0.0, theta.sin(), theta.cos())).unwrap();
            assert!((py.y - k.cy - k.fy * theta).abs() < 1e-9 && (py.x - k.cx).abs() < 1e-9, "θ={theta_deg}: {py}");
        }
        // 45° between the axes at θ = 60°: offsets fx·θ·cos45°, fy·θ·sin45°.
        let theta = 60f64.to_radians();
        let d = Vector3::new(theta.sin() * 0.5f64.sqrt(), theta.sin() * 0.5f64.sqrt(), theta.cos());
        let px = project(&cam, &Point3::from(d)).unwrap();
        let expected = Point2::new(k.cx + k.fx * theta * 0.5f64.sqrt(), k.cy + k.fy * theta * 0.5f64.sqrt());
        assert!((px - expected).norm() < 1e-9, "{px} vs {expected}");
    }

    #[test]
    fn fisheye_sees_exactly_its_image_circle() {
        let cam = fisheye(); // 190°: sees slightly behind its own plane.
        let inside = 94.9f64.to_radians();
        let outside = 95.1f64.to_radians();
        assert!(project(&cam, &Point3::new(inside.sin(), 0.0, inside.cos())).is_some());
        assert!(project(&cam, &Point3::new(outside.sin(), 0.0, outside.cos())).is_none());
        assert!(project(&cam, &Point3::new(0.0, 0.0, -1.0)).is_none(), "straight behind");
        assert!(project(&cam, &Point3::origin()).is_none(), "camera centre");
        let k = cam.intrinsics;
        assert!(unproject(&cam, &Point2::new(k.cx + k.fx * inside, k.cy)).is_some());
        assert!(unproject(&cam, &Point2::new(k.cx + k.fx * outside, k.cy)).is_none());
    }

    #[test]
    fn unproject_after_project_returns_the_ray() {
        // Up to just inside the fisheye's 95° half-angle (the rim itself is tested above).
        for (cam, max_theta) in [(pinhole(), 80f64.to_radians()), (fisheye(), 94.99f64.to_radians())] {
            for (ray, depth) in grid_rays(max_theta) {
                let px = project(&cam, &Point3::from(ray * depth)).unwrap();
                let back = unproject(&cam, &px).unwrap();
                assert!((back.into_inner() - ray).norm() < 1e-9, "{:?}: {ray} -> {px} -> {back:?}", cam.model);
            }
        }
    }

    #[test]
    fn project_after_unproject_returns_the_pixel() {
        for cam in [pinhole(), fisheye()] {
            let k = cam.intrinsics;
            let mut tested = 0;
            // Every 7th pixel position plus a fractional offset, edges included.
            for v in (0..=k.height).step_by(7) {
                for u in (0..=k.width).step_by(7) {
                    let px = Point2::new(f64::from(u) - 0.5 + 0.37 * f64::from(v % 3), f64::from(v) - 0.5);
                    let Some(ray) = unproject(&cam, &px) else {
                        assert!(matches!(cam.model, CameraModel::FisheyeEquidistant { .. }), "pinhole pixels always unproject");
                        continue;
                    };
                    let back = project(&cam, &Point3::from(ray.into_inner() * 0.4)).unwrap();
                    assert!((back - px).norm() < 1e-8, "{:?}: {px} -> {back}", cam.model);
                    tested += 1;
                }
            }
            assert!(tested > 4000, "{:?}: only {tested} pixels had rays", cam.model);
        }
    }

    #[test]
    fn field_of_view_matches_the_formulas() {
        // Centred pinhole, 640 px wide, fx = 320: each half spans atan(320/320) = 45°.
        let cam = camera(CameraModel::Pinhole, Intrinsics::centred(640, 480, 320.0, 320.0));
        let (h, v) = field_of_view(&cam);
        assert!((h.to_degrees() - 90.0).abs() < 1e-9, "{}", h.to_degrees());
        assert!((v.to_degrees() - 2.0 * (240f64 / 320.0).atan().to_degrees()).abs() < 1e-9);
        // Fisheye whose circle is inscribed: W = fx·fov → the horizontal span is the full fov.
        let fov = 150f64.to_radians();
        let cam = camera(CameraModel::FisheyeEquidistant { fov_max_deg: 150.0 }, Intrinsics::centred(640, 640, 640.0 / fov, 640.0 / fov));
        let (h, v) = field_of_view(&cam);
        assert!((h - fov).abs() < 1e-9 && (v - fov).abs() < 1e-9, "{h} {v}");
    }
}
