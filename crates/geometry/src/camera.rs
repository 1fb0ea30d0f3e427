//! The pinhole camera model with Brown radial distortion.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Newton iterations allowed when inverting the distortion polynomial; it converges
/// quadratically, so a handful is plenty inside the image.
const UNDISTORT_MAX_ITERATIONS: usize = 30;

/// Stop the undistortion iteration once the radius changes by less than this (normalised units).
const UNDISTORT_TOLERANCE: f64 = 1e-15;

/// Brown radial lens distortion acting on normalised image coordinates.
///
/// With `(x, y)` the ideal (pinhole) normalised coordinates `X / Z, Y / Z` of a point in the
/// camera frame and `r² = x² + y²`, the distorted coordinates are
///
/// ```text
/// x_d = x (1 + k1 r² + k2 r⁴),   y_d = y (1 + k1 r² + k2 r⁴)
/// ```
///
/// Negative `k1` is barrel distortion (wide end of a zoom lens), positive is pincushion.
/// [`Default`] is no distortion.
///
/// ```
/// use gaugebot_geometry::RadialDistortion;
///
/// let barrel = RadialDistortion { k1: -0.06, k2: 0.0 };
/// let distorted = barrel.distort([0.5, 0.2]);
/// assert!(distorted[0] < 0.5); // barrel pulls points toward the centre
/// let back = barrel.undistort(distorted);
/// assert!((back[0] - 0.5).abs() < 1e-12 && (back[1] - 0.2).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RadialDistortion {
    /// Coefficient of `r²` (dimensionless, normalised coordinates).
    pub k1: f64,
    /// Coefficient of `r⁴` (dimensionless, normalised coordinates).
    pub k2: f64,
}

impl RadialDistortion {
    /// No distortion (the same as [`Default`]).
    pub const NONE: RadialDistortion = RadialDistortion { k1: 0.0, k2: 0.0 };

    /// Whether both coefficients are exactly zero.
    pub fn is_none(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0
    }

    /// The radial scale factor `1 + k1 r² + k2 r⁴` at squared radius `r2`.
    fn factor(&self, r2: f64) -> f64 {
        1.0 + r2 * (self.k1 + r2 * self.k2)
    }

    /// Maps ideal normalised coordinates to distorted normalised coordinates.
    pub fn distort(&self, xn: [f64; 2]) -> [f64; 2] {
        let s = self.factor(xn[0] * xn[0] + xn[1] * xn[1]);
        [xn[0] * s, xn[1] * s]
    }

    /// Maps distorted normalised coordinates back to ideal normalised coordinates.
    ///
    /// Solves `r (1 + k1 r² + k2 r⁴) = r_d` for the ideal radius `r` by Newton's method
    /// started at `r = r_d`, then rescales. This converges (monotonically) wherever the
    /// distortion is invertible, i.e. while `1 + 3 k1 r² + 5 k2 r⁴ > 0`, which holds for
    /// `|k1|, |k2| < 0.5` everywhere inside the image of a camera with up to about 70°
    /// horizontal field of view. Outside that region it returns its best estimate.
    pub fn undistort(&self, xd: [f64; 2]) -> [f64; 2] {
        let rd = xd[0].hypot(xd[1]);
        if self.is_none() || rd == 0.0 {
            return xd;
        }
        let mut r = rd;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let r2 = r * r;
            let f = r * self.factor(r2) - rd;
            let slope = 1.0 + r2 * (3.0 * self.k1 + 5.0 * self.k2 * r2);
            if slope <= f64::EPSILON {
                // Past the turning point of the distortion curve: no unique inverse.
                break;
            }
            let step = f / slope;
            r -= step;
            if step.abs() <= UNDISTORT_TOLERANCE * rd.max(1.0) {
                break;
            }
        }
        let s = r / rd;
        [xd[0] * s, xd[1] * s]
    }
}

/// A pinhole camera with square pixels and radial distortion.
///
/// Conventions (see the crate docs): the camera frame has x right, y down and z forward along
/// the optical axis; pixel coordinates are continuous with pixel `(i, j)` covering
/// `[i, i+1) × [j, j+1)`, so the centre of a `w × h` image is `(w/2, h/2)`.
///
/// A point `P = (X, Y, Z)` in the camera frame projects to
/// `pixel = f · distort(X/Z, Y/Z) + principal_point`.
///
/// ```
/// use gaugebot_geometry::{PinholeCamera, RadialDistortion};
/// use nalgebra::Vector3;
///
/// let camera = PinholeCamera {
///     width_px: 640,
///     height_px: 480,
///     focal_length_px: 500.0,
///     principal_point_px: [320.0, 240.0],
///     distortion: RadialDistortion::default(),
/// };
/// let pixel = camera.pixel_from_camera(Vector3::new(0.1, 0.0, 1.0)).unwrap();
/// assert!((pixel[0] - 370.0).abs() < 1e-12 && (pixel[1] - 240.0).abs() < 1e-12);
/// // Points behind the camera have no image.
/// assert!(camera.pixel_from_camera(Vector3::new(0.0, 0.0, -1.0)).is_none());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Focal length in pixels (`fx = fy`: square pixels).
    pub focal_length_px: f64,
    /// Principal point `[x, y]` in continuous pixel coordinates.
    pub principal_point_px: [f64; 2],
    /// Radial distortion of the lens.
    pub distortion: RadialDistortion,
}

impl PinholeCamera {
    /// A distortion-free camera with the principal point at the image centre.
    pub fn ideal(width_px: u32, height_px: u32, focal_length_px: f64) -> PinholeCamera {
        PinholeCamera {
            width_px,
            height_px,
            focal_length_px,
            principal_point_px: [f64::from(width_px) / 2.0, f64::from(height_px) / 2.0],
            distortion: RadialDistortion::NONE,
        }
    }

    /// The intrinsic matrix `K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]` (no distortion), mapping
    /// homogeneous ideal normalised coordinates to homogeneous pixels.
    pub fn intrinsic_matrix(&self) -> Matrix3<f64> {
        let f = self.focal_length_px;
        let [cx, cy] = self.principal_point_px;
        Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0)
    }

    /// Whether a continuous pixel position lies inside the image `[0, w) × [0, h)`.
    pub fn contains_pixel(&self, pixel: [f64; 2]) -> bool {
        (0.0..f64::from(self.width_px)).contains(&pixel[0])
            && (0.0..f64::from(self.height_px)).contains(&pixel[1])
    }

    /// Distorted normalised coordinates of a pixel.
    fn normalized_from_pixel(&self, pixel: [f64; 2]) -> [f64; 2] {
        let f = self.focal_length_px;
        [
            (pixel[0] - self.principal_point_px[0]) / f,
            (pixel[1] - self.principal_point_px[1]) / f,
        ]
    }

    /// The pixel of distorted normalised coordinates.
    fn pixel_from_normalized(&self, xd: [f64; 2]) -> [f64; 2] {
        let f = self.focal_length_px;
        [
            f * xd[0] + self.principal_point_px[0],
            f * xd[1] + self.principal_point_px[1],
        ]
    }

    /// Projects a point given in the camera frame to (distorted) pixel coordinates.
    ///
    /// `None` if the point is not in front of the camera (`z <= 0`).
    pub fn pixel_from_camera(&self, point_in_camera: Vector3<f64>) -> Option<[f64; 2]> {
        let z = point_in_camera.z;
        if z <= 0.0 || !z.is_finite() {
            return None;
        }
        let xn = [point_in_camera.x / z, point_in_camera.y / z];
        Some(self.pixel_from_normalized(self.distortion.distort(xn)))
    }

    /// The unit direction, in the camera frame, of the ray through a (distorted) pixel.
    ///
    /// Inverse of [`pixel_from_camera`](Self::pixel_from_camera): for any depth `d > 0`,
    /// `pixel_from_camera(ray_from_pixel(p) * d) == Some(p)` up to rounding.
    pub fn ray_from_pixel(&self, pixel: [f64; 2]) -> Vector3<f64> {
        let [x, y] = self.distortion.undistort(self.normalized_from_pixel(pixel));
        Vector3::new(x, y, 1.0).normalize()
    }

    /// Removes lens distortion from a pixel position: the pixel where an ideal pinhole camera
    /// with the same `K` would see the same ray. Homographies act on such ideal pixels.
    pub fn undistort_pixel(&self, pixel: [f64; 2]) -> [f64; 2] {
        self.pixel_from_normalized(self.distortion.undistort(self.normalized_from_pixel(pixel)))
    }

    /// Applies lens distortion to an ideal pinhole pixel position (inverse of
    /// [`undistort_pixel`](Self::undistort_pixel)).
    pub fn distort_pixel(&self, ideal_pixel: [f64; 2]) -> [f64; 2] {
        self.pixel_from_normalized(
            self.distortion
                .distort(self.normalized_from_pixel(ideal_pixel)),
        )
    }

    /// The horizontal field of view in radians: the angle between the rays through the
    /// left and right image edges on the principal point's row.
    ///
    /// This includes distortion and an off-centre principal point; barrel distortion widens
    /// it beyond the paraxial `2 atan(w / 2f)` (see
    /// [`paraxial_horizontal_fov_rad`](Self::paraxial_horizontal_fov_rad)).
    pub fn horizontal_fov_rad(&self) -> f64 {
        let cy = self.principal_point_px[1];
        let left = self.ray_from_pixel([0.0, cy]);
        let right = self.ray_from_pixel([f64::from(self.width_px), cy]);
        left.angle(&right)
    }

    /// The vertical field of view in radians, like
    /// [`horizontal_fov_rad`](Self::horizontal_fov_rad) along the principal point's column.
    pub fn vertical_fov_rad(&self) -> f64 {
        let cx = self.principal_point_px[0];
        let top = self.ray_from_pixel([cx, 0.0]);
        let bottom = self.ray_from_pixel([cx, f64::from(self.height_px)]);
        top.angle(&bottom)
    }

    /// The horizontal field of view of the ideal pinhole (distortion ignored), in radians:
    /// `atan(cx / f) + atan((w - cx) / f)`.
    pub fn paraxial_horizontal_fov_rad(&self) -> f64 {
        let f = self.focal_length_px;
        let cx = self.principal_point_px[0];
        (cx / f).atan() + ((f64::from(self.width_px) - cx) / f).atan()
    }

    /// The seed paper's eq. 3-5: the pan/tilt offsets (radians, head convention: positive pan
    /// turns right, positive tilt looks up) that bring `pixel` to the principal point:
    /// `pan = atan(dx / f)`, `tilt = -atan(dy / f)`, where `(dx, dy)` is the undistorted
    /// pixel offset from the principal point.
    ///
    /// This is a first-order formula, good for visual servoing: it is exact for pixels on the
    /// principal point's column (any tilt) and on its row when the head is level; otherwise
    /// the pan is short by about a factor `cos(tilt)`, so repeating the step shrinks the
    /// error by roughly `1 - cos(tilt)` each time. Use
    /// [`PtzMount::pan_tilt_toward_pixel`](crate::PtzMount::pan_tilt_toward_pixel) for the
    /// exact pose, which depends on the current tilt.
    ///
    /// ```
    /// use gaugebot_geometry::PinholeCamera;
    ///
    /// let camera = PinholeCamera::ideal(768, 432, 600.0);
    /// let (pan_rad, tilt_rad) = camera.pan_tilt_offset_to_pixel([384.0 + 600.0, 216.0]);
    /// assert!((pan_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12); // right of centre
    /// assert_eq!(tilt_rad, 0.0);
    /// let (_, tilt_rad) = camera.pan_tilt_offset_to_pixel([384.0, 100.0]);
    /// assert!(tilt_rad > 0.0); // above the centre: tilt up
    /// ```
    pub fn pan_tilt_offset_to_pixel(&self, pixel: [f64; 2]) -> (f64, f64) {
        let [x, y] = self.distortion.undistort(self.normalized_from_pixel(pixel));
        (x.atan(), -y.atan())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn config() -> Config {
        Config {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x6a_75_67_65),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn distorted_camera() -> PinholeCamera {
        PinholeCamera {
            width_px: 768,
            height_px: 432,
            focal_length_px: 593.0,
            principal_point_px: [390.0, 210.0],
            distortion: RadialDistortion {
                k1: -0.06,
                k2: 0.01,
            },
        }
    }

    #[test]
    fn no_distortion_is_identity() {
        let none = RadialDistortion::default();
        assert_eq!(none.distort([0.3, -0.4]), [0.3, -0.4]);
        assert_eq!(none.undistort([0.3, -0.4]), [0.3, -0.4]);
        assert_eq!(none.undistort([0.0, 0.0]), [0.0, 0.0]);
    }

    #[test]
    fn barrel_pulls_in_pincushion_pushes_out() {
        let p = [0.4, 0.3];
        let barrel = RadialDistortion { k1: -0.1, k2: 0.0 }.distort(p);
        let pincushion = RadialDistortion { k1: 0.1, k2: 0.0 }.distort(p);
        assert!(barrel[0] < p[0] && barrel[1] < p[1]);
        assert!(pincushion[0] > p[0] && pincushion[1] > p[1]);
    }

    #[test]
    fn principal_point_projects_along_axis() {
        let camera = distorted_camera();
        let ray = camera.ray_from_pixel(camera.principal_point_px);
        assert!((ray - Vector3::z()).norm() < 1e-15);
        let pixel = camera
            .pixel_from_camera(Vector3::new(0.0, 0.0, 3.0))
            .unwrap();
        assert_eq!(pixel, camera.principal_point_px);
    }

    #[test]
    fn behind_or_at_camera_has_no_pixel() {
        let camera = distorted_camera();
        assert!(
            camera
                .pixel_from_camera(Vector3::new(1.0, 1.0, 0.0))
                .is_none()
        );
        assert!(
            camera
                .pixel_from_camera(Vector3::new(1.0, 1.0, -2.0))
                .is_none()
        );
    }

    #[test]
    fn ray_axes_follow_image_axes() {
        let camera = PinholeCamera::ideal(640, 480, 500.0);
        let right = camera.ray_from_pixel([600.0, 240.0]);
        let down = camera.ray_from_pixel([320.0, 470.0]);
        assert!(right.x > 0.0 && right.y.abs() < 1e-15);
        assert!(down.y > 0.0 && down.x.abs() < 1e-15);
    }

    #[test]
    fn fov_of_ideal_camera() {
        let camera = PinholeCamera::ideal(1000, 500, 500.0);
        let expected = 2.0 * 1.0f64.atan();
        assert!((camera.horizontal_fov_rad() - expected).abs() < 1e-12);
        assert!((camera.paraxial_horizontal_fov_rad() - expected).abs() < 1e-12);
        assert!((camera.vertical_fov_rad() - 2.0 * 0.5f64.atan()).abs() < 1e-12);
    }

    #[test]
    fn barrel_widens_fov() {
        let mut camera = PinholeCamera::ideal(768, 432, 593.0);
        let ideal = camera.horizontal_fov_rad();
        camera.distortion.k1 = -0.06;
        assert!(camera.horizontal_fov_rad() > ideal);
    }

    #[test]
    fn undistort_and_distort_pixel_round_trip() {
        let camera = distorted_camera();
        let pixel = [10.0, 420.0];
        let ideal = camera.undistort_pixel(pixel);
        // Barrel: the ideal pixel lies farther out than the distorted one.
        assert!(ideal[0] < pixel[0] && ideal[1] > pixel[1]);
        let back = camera.distort_pixel(ideal);
        assert!((back[0] - pixel[0]).abs() < 1e-9 && (back[1] - pixel[1]).abs() < 1e-9);
    }

    #[test]
    fn contains_pixel_is_half_open() {
        let camera = PinholeCamera::ideal(4, 3, 10.0);
        assert!(camera.contains_pixel([0.0, 0.0]));
        assert!(camera.contains_pixel([3.999, 2.999]));
        assert!(!camera.contains_pixel([4.0, 1.0]));
        assert!(!camera.contains_pixel([1.0, -0.001]));
    }

    #[test]
    fn offset_formula_is_exact_on_the_centre_cross() {
        let camera = PinholeCamera::ideal(768, 432, 600.0);
        let (pan, tilt) = camera.pan_tilt_offset_to_pixel([384.0 - 300.0, 216.0]);
        assert!((pan + 0.5f64.atan()).abs() < 1e-15 && tilt == 0.0);
        let (pan, tilt) = camera.pan_tilt_offset_to_pixel([384.0, 216.0 + 150.0]);
        assert!(pan == 0.0 && (tilt + 0.25f64.atan()).abs() < 1e-15);
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn distortion_round_trip(
            x in -0.7..0.7f64,
            y in -0.45..0.45f64,
            k1 in -0.49..0.49f64,
            k2 in -0.49..0.49f64,
        ) {
            let distortion = RadialDistortion { k1, k2 };
            let r2 = x * x + y * y;
            // Only where the distortion is invertible (monotonic in the radius).
            prop_assume!(1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 > 0.05);
            let back = distortion.undistort(distortion.distort([x, y]));
            prop_assert!((back[0] - x).abs() < 1e-12, "{back:?} vs {x}");
            prop_assert!((back[1] - y).abs() < 1e-12, "{back:?} vs {y}");
        }

        #[test]
        fn pixel_ray_round_trip(
            u in 0.0..768.0f64,
            v in 0.0..432.0f64,
            depth in 0.1..50.0f64,
            zoom in prop::sample::select(vec![1.0, 1.5, 3.0, 7.0, 20.0]),
        ) {
            let lens = crate::ZoomLens { principal_offset_px: [12.0, -7.0], ..Default::default() };
            let camera = lens.camera(zoom, 768, 432);
            let ray = camera.ray_from_pixel([u, v]);
            prop_assert!((ray.norm() - 1.0).abs() < 1e-12);
            let pixel = camera.pixel_from_camera(ray * depth).unwrap();
            prop_assert!((pixel[0] - u).abs() < 1e-6 && (pixel[1] - v).abs() < 1e-6);
        }
    }
}
