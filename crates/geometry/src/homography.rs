//! Plane projective transforms and the homography from a world plane to the image.

use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, SVD, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;

/// `w` values (relative to the size of the terms summed into it) below this count as zero:
/// the point maps to the line at infinity.
const RELATIVE_W_EPSILON: f64 = 1e-12;

/// The determinant of a unit-Frobenius-norm matrix below this counts as singular. (The largest
/// such determinant is `3^(-3/2) ≈ 0.19`.)
const SINGULAR_DETERMINANT: f64 = 1e-14;

/// The DLT system is degenerate (more than a one-dimensional null space) when its
/// second-smallest singular value is below this fraction of the largest.
const DLT_RANK_TOLERANCE: f64 = 1e-10;

/// A plane projective transform acting on `[x, y]` points (usually pixels):
/// `[x', y', w']ᵀ = H [x, y, 1]ᵀ`, result `[x'/w', y'/w']`.
///
/// Named like transforms (`image_from_template`), homographies compose right to left:
/// `a_from_c = a_from_b.compose(&b_from_c)`. The matrix is defined up to scale;
/// [`normalized`](Self::normalized) picks `h33 = 1`. Serialised as its three rows.
///
/// ```
/// use gaugebot_geometry::Homography;
///
/// let image_from_template = Homography::translation(100.0, 50.0).compose(&Homography::scaling(2.0, 2.0));
/// let p = image_from_template.apply([3.0, 4.0]).unwrap();
/// assert_eq!(p, [106.0, 58.0]); // scaled first, then translated
/// let template_from_image = image_from_template.inverse().unwrap();
/// let back = template_from_image.apply(p).unwrap();
/// assert!((back[0] - 3.0).abs() < 1e-12 && (back[1] - 4.0).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[[f64; 3]; 3]", into = "[[f64; 3]; 3]")]
pub struct Homography(pub Matrix3<f64>);

impl From<[[f64; 3]; 3]> for Homography {
    fn from(rows: [[f64; 3]; 3]) -> Self {
        Homography::from_rows(rows)
    }
}

impl From<Homography> for [[f64; 3]; 3] {
    fn from(h: Homography) -> Self {
        h.to_rows()
    }
}

impl Default for Homography {
    /// The identity.
    fn default() -> Self {
        Homography::identity()
    }
}

impl Homography {
    /// The identity transform.
    pub fn identity() -> Homography {
        Homography(Matrix3::identity())
    }

    /// Scales `x` by `sx` and `y` by `sy` about the origin.
    pub fn scaling(sx: f64, sy: f64) -> Homography {
        Homography(Matrix3::new(sx, 0.0, 0.0, 0.0, sy, 0.0, 0.0, 0.0, 1.0))
    }

    /// Adds `(tx, ty)` to every point.
    pub fn translation(tx: f64, ty: f64) -> Homography {
        Homography(Matrix3::new(1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0))
    }

    /// The matrix as rows: `rows[i][j] = H[(i, j)]`.
    pub fn to_rows(&self) -> [[f64; 3]; 3] {
        let m = &self.0;
        [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ]
    }

    /// The homography with matrix rows `rows` (inverse of [`to_rows`](Self::to_rows)).
    pub fn from_rows(rows: [[f64; 3]; 3]) -> Homography {
        let [a, b, c] = rows;
        Homography(Matrix3::new(
            a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2],
        ))
    }

    /// Maps a point. `None` when it goes to infinity (`w ≈ 0`) or the result is not finite.
    pub fn apply(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let m = &self.0;
        let [x, y] = p;
        let terms = [m[(2, 0)] * x, m[(2, 1)] * y, m[(2, 2)]];
        let w = terms[0] + terms[1] + terms[2];
        let scale = terms[0].abs() + terms[1].abs() + terms[2].abs();
        if w.is_nan() || w.abs() <= RELATIVE_W_EPSILON * scale {
            return None;
        }
        let mapped = [
            (m[(0, 0)] * x + m[(0, 1)] * y + m[(0, 2)]) / w,
            (m[(1, 0)] * x + m[(1, 1)] * y + m[(1, 2)]) / w,
        ];
        (mapped[0].is_finite() && mapped[1].is_finite()).then_some(mapped)
    }

    /// The map restricted to the points `t * direction` of one ray from the origin: many
    /// points along it then cost two multiply-adds per coordinate and one division.
    pub fn along_ray(&self, direction: [f64; 2]) -> RayMap {
        let m = &self.0;
        let [dx, dy] = direction;
        RayMap {
            x: [m[(0, 0)] * dx + m[(0, 1)] * dy, m[(0, 2)]],
            y: [m[(1, 0)] * dx + m[(1, 1)] * dy, m[(1, 2)]],
            w: [m[(2, 0)] * dx + m[(2, 1)] * dy, m[(2, 2)]],
            w_scale: (m[(2, 0)] * dx).abs() + (m[(2, 1)] * dy).abs(),
        }
    }

    /// The Jacobian `[[du/dx, du/dy], [dv/dx, dv/dy]]` at `p`, `None` at infinity.
    pub fn jacobian(&self, p: [f64; 2]) -> Option<[[f64; 2]; 2]> {
        let m = &self.0;
        let [x, y] = p;
        let w = m[(2, 0)] * x + m[(2, 1)] * y + m[(2, 2)];
        let [u, v] = self.apply(p)?;
        let row = |r: usize, t: f64| {
            [
                (m[(r, 0)] - t * m[(2, 0)]) / w,
                (m[(r, 1)] - t * m[(2, 1)]) / w,
            ]
        };
        Some([row(0, u), row(1, v)])
    }

    /// The local squeeze at `p`: the smaller over the larger singular value of the
    /// Jacobian (1 where a circle maps to a circle, the cosine of the view angle for a plane
    /// seen at an angle), with the Jacobian's determinant; `None` at infinity or where the
    /// map collapses.
    pub fn squeeze_at(&self, p: [f64; 2]) -> Option<(f64, f64)> {
        let [[a, b], [c, d]] = self.jacobian(p)?;
        let det = a * d - b * c;
        let sum2 = a * a + b * b + c * c + d * d;
        if !(sum2.is_finite() && sum2 > 0.0) {
            return None;
        }
        // Singular values: s1^2 + s2^2 = sum2, s1 s2 = |det|.
        let root = (sum2 * sum2 - 4.0 * det * det).max(0.0).sqrt();
        let (s1_2, s2_2) = ((sum2 + root) / 2.0, (sum2 - root) / 2.0);
        Some(((s2_2 / s1_2).sqrt(), det))
    }

    /// The inverse transform, normalised; `None` if the matrix is (numerically) singular.
    pub fn inverse(&self) -> Option<Homography> {
        let norm = self.0.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return None;
        }
        let unit = self.0 / norm;
        if unit.determinant().abs() < SINGULAR_DETERMINANT {
            return None;
        }
        unit.try_inverse().map(|m| Homography(m).normalized())
    }

    /// `self ∘ rhs`: applies `rhs` first, then `self`.
    pub fn compose(&self, rhs: &Homography) -> Homography {
        Homography(self.0 * rhs.0)
    }

    /// The same transform scaled so that `h33 = 1`, or to unit Frobenius norm if `h33 ≈ 0`
    /// (a zero matrix is returned unchanged).
    pub fn normalized(&self) -> Homography {
        let norm = self.0.norm();
        if norm.is_nan() || norm == 0.0 {
            return *self;
        }
        let h33 = self.0[(2, 2)];
        if h33.abs() > RELATIVE_W_EPSILON * norm {
            Homography(self.0 / h33)
        } else {
            Homography(self.0 / norm)
        }
    }

    /// The homography mapping each `src[i]` to `dst[i]`: the normalised direct linear
    /// transform (Hartley normalisation of both point sets, SVD null vector), least squares
    /// in the algebraic error for more than four points. The result is normalised.
    ///
    /// `None` if there are fewer than four pairs, the slices differ in length, a coordinate is
    /// not finite, or the configuration is degenerate (e.g. three of four points collinear).
    ///
    /// ```
    /// use gaugebot_geometry::Homography;
    ///
    /// let src = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    /// let dst = [[10.0, 10.0], [30.0, 12.0], [28.0, 35.0], [9.0, 30.0]];
    /// let h = Homography::from_correspondences(&src, &dst).unwrap();
    /// let p = h.apply([1.0, 1.0]).unwrap();
    /// assert!((p[0] - 28.0).abs() < 1e-9 && (p[1] - 35.0).abs() < 1e-9);
    /// // Collinear points determine no homography.
    /// let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
    /// assert!(Homography::from_correspondences(&line, &dst).is_none());
    /// ```
    pub fn from_correspondences(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Option<Homography> {
        let n = src.len();
        if n < 4 || dst.len() != n {
            return None;
        }
        if src.iter().chain(dst).flatten().any(|c| !c.is_finite()) {
            return None;
        }
        let (src_norm_from_src, src_norm) = hartley_normalize(src)?;
        let (dst_norm_from_dst, dst_norm) = hartley_normalize(dst)?;

        // Two rows per pair; pad with zero rows to at least 9 so the SVD yields all of V.
        let rows = (2 * n).max(9);
        let mut a = DMatrix::<f64>::zeros(rows, 9);
        for (i, (p, q)) in src_norm.iter().zip(&dst_norm).enumerate() {
            let [x, y] = *p;
            let [u, v] = *q;
            let r = 2 * i;
            // u = (h1·p) / (h3·p), v = (h2·p) / (h3·p), p = (x, y, 1).
            a.row_mut(r)
                .copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
            a.row_mut(r + 1)
                .copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
        }
        let svd = SVD::new(a, false, true);
        let v_t = svd.v_t?;
        let sigma = &svd.singular_values; // sorted in descending order
        if sigma[7].is_nan() || sigma[7] <= DLT_RANK_TOLERANCE * sigma[0] {
            return None;
        }
        let h = v_t.row(8);
        let normalized = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        let dst_from_dst_norm = dst_norm_from_dst.inverse()?;
        let dst_from_src = dst_from_dst_norm
            .compose(&Homography(normalized))
            .compose(&src_norm_from_src);
        // A singular solution (e.g. three collinear points among four) is no homography.
        dst_from_src.inverse()?;
        Some(dst_from_src.normalized())
    }
}

/// Hartley normalisation: the similarity moving the centroid to the origin and the mean
/// distance from it to `√2`, and the moved points. `None` if all points coincide.
fn hartley_normalize(points: &[[f64; 2]]) -> Option<(Homography, Vec<[f64; 2]>)> {
    let n = points.len() as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let mean_distance = points
        .iter()
        .map(|p| (p[0] - cx).hypot(p[1] - cy))
        .sum::<f64>()
        / n;
    if mean_distance.is_nan() || mean_distance == 0.0 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_distance;
    let transform = Homography::scaling(s, s).compose(&Homography::translation(-cx, -cy));
    let moved = points
        .iter()
        .map(|p| [s * (p[0] - cx), s * (p[1] - cy)])
        .collect();
    Some((transform, moved))
}

/// The homography mapping points of a world plane to ideal (undistorted) image pixels.
///
/// The plane's local coordinates `(u, v)` (metres if the axes are unit vectors) are the world
/// point `origin_in_world + u * axis_u + v * axis_v`. With `camera_from_world = [R | t]` this
/// is `image_from_plane = K [R·axis_u, R·axis_v, R·origin + t]`, normalised.
///
/// Distortion is ignored: compare its output with
/// [`PinholeCamera::undistort_pixel`] of observed pixels.
///
/// ```
/// use gaugebot_geometry::{image_from_plane, PanTilt, PinholeCamera, PtzMount};
/// use nalgebra::{Point3, Vector3};
///
/// let camera = PinholeCamera::ideal(768, 432, 600.0);
/// let mount = PtzMount::default();
/// let camera_from_world = mount.world_from_camera(PanTilt::default()).inverse();
/// // A wall 2 m ahead; plane coordinates u right, v up, origin on the optical axis.
/// let image_from_wall = image_from_plane(
///     &camera,
///     &camera_from_world,
///     Point3::new(0.0, 2.0, 0.0),
///     Vector3::x(),
///     Vector3::z(),
/// );
/// let pixel = image_from_wall.apply([0.1, 0.0]).unwrap();
/// assert!((pixel[0] - (384.0 + 30.0)).abs() < 1e-9 && (pixel[1] - 216.0).abs() < 1e-9);
/// ```
pub fn image_from_plane(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    origin_in_world: Point3<f64>,
    axis_u: Vector3<f64>,
    axis_v: Vector3<f64>,
) -> Homography {
    let rotation = camera_from_world.rotation;
    let columns = Matrix3::from_columns(&[
        rotation * axis_u,
        rotation * axis_v,
        (camera_from_world * origin_in_world).coords,
    ]);
    Homography(camera.intrinsic_matrix() * columns).normalized()
}

/// A [`Homography`] along one ray from the origin ([`Homography::along_ray`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayMap {
    /// Numerators and denominator as `slope * t + offset`.
    x: [f64; 2],
    y: [f64; 2],
    w: [f64; 2],
    /// The size of the denominator's direction terms, for the test at infinity.
    w_scale: f64,
}

impl RayMap {
    /// Maps the point `t * direction`, as [`Homography::apply`] does (the same test at
    /// infinity; the rounding may differ in the last bits).
    #[inline]
    pub fn at(&self, t: f64) -> Option<[f64; 2]> {
        let w = self.w[0] * t + self.w[1];
        let scale = self.w_scale * t.abs() + self.w[1].abs();
        if w.is_nan() || w.abs() <= RELATIVE_W_EPSILON * scale {
            return None;
        }
        let mapped = [
            (self.x[0] * t + self.x[1]) / w,
            (self.y[0] * t + self.y[1]) / w,
        ];
        (mapped[0].is_finite() && mapped[1].is_finite()).then_some(mapped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{PanTilt, PtzMount};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn config() -> Config {
        Config {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x68_6f_6d),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn close(a: [f64; 2], b: [f64; 2], tolerance: f64) -> bool {
        (a[0] - b[0]).abs() <= tolerance && (a[1] - b[1]).abs() <= tolerance
    }

    /// A random, well-conditioned homography on a 768 × 432 image: the image corners moved
    /// by up to `jitter_px`, the kind of perspective a gauge face shows.
    fn homography_strategy() -> impl Strategy<Value = Homography> {
        prop::array::uniform8(-120.0..120.0f64).prop_map(|jitter| {
            let corners = [[0.0, 0.0], [768.0, 0.0], [768.0, 432.0], [0.0, 432.0]];
            let moved: Vec<[f64; 2]> = corners
                .iter()
                .enumerate()
                .map(|(i, c)| [c[0] + jitter[2 * i], c[1] + jitter[2 * i + 1]])
                .collect();
            Homography::from_correspondences(&corners, &moved).expect("quadrilateral is convex")
        })
    }

    fn point_strategy() -> impl Strategy<Value = [f64; 2]> {
        prop::array::uniform2(0.0..768.0f64).prop_map(|[x, y]| [x, y * 432.0 / 768.0])
    }

    /// A small deterministic generator for noise (so tests need no `rand`).
    struct SplitMix64(u64);

    impl SplitMix64 {
        fn next_f64(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn ray_maps_agree_with_apply() {
        let maps = [
            Homography::from_rows([[2.0, 0.1, 30.0], [-0.2, 1.8, 40.0], [1e-3, -2e-3, 1.0]]),
            // A strong perspective whose horizon crosses the rays.
            Homography::from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.0, 1.0]]),
        ];
        for h in &maps {
            for k in 0..24 {
                let a = k as f64 * std::f64::consts::PI / 12.0;
                let d = [a.sin(), -a.cos()];
                let ray = h.along_ray(d);
                for t in [0.0, 0.5, 1.0, 1.9, 2.0, 2.1, 7.5, 40.0] {
                    let (want, got) = (h.apply([t * d[0], t * d[1]]), ray.at(t));
                    match (want, got) {
                        (Some(w), Some(g)) => {
                            let err = (w[0] - g[0]).hypot(w[1] - g[1]);
                            assert!(err <= 1e-9 * (1.0 + w[0].hypot(w[1])), "{w:?} {g:?}");
                        }
                        (None, None) => {}
                        // Only at the horizon may the rounding put one on each side.
                        _ => assert!((1.0 + 0.5 * t * d[0]).abs() < 1e-9, "{t} {d:?}"),
                    }
                }
            }
        }
        let h = maps[1];
        assert_eq!(h.along_ray([-1.0, 0.0]).at(2.0), None);
    }

    #[test]
    fn identity_scaling_translation() {
        let p = [3.0, -2.0];
        assert_eq!(Homography::identity().apply(p), Some(p));
        assert_eq!(Homography::scaling(2.0, 3.0).apply(p), Some([6.0, -6.0]));
        assert_eq!(
            Homography::translation(1.0, 1.0).apply(p),
            Some([4.0, -1.0])
        );
        assert_eq!(Homography::default(), Homography::identity());
    }

    #[test]
    fn compose_applies_rhs_first() {
        let a_from_b = Homography::scaling(2.0, 2.0);
        let b_from_c = Homography::translation(1.0, 0.0);
        let a_from_c = a_from_b.compose(&b_from_c);
        assert_eq!(a_from_c.apply([0.0, 0.0]), Some([2.0, 0.0]));
    }

    #[test]
    fn rows_round_trip() {
        let rows = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
        let h = Homography::from_rows(rows);
        assert_eq!(h.0[(0, 2)], 3.0);
        assert_eq!(h.0[(2, 0)], 7.0);
        assert_eq!(h.to_rows(), rows);
        assert_eq!(<[[f64; 3]; 3]>::from(Homography::from(rows)), rows);
    }

    #[test]
    fn point_at_infinity_has_no_image() {
        let h = Homography::from_rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]);
        assert!(h.apply([0.0, 5.0]).is_none());
        assert!(h.apply([1.0, 5.0]).is_some());
    }

    #[test]
    fn singular_has_no_inverse() {
        let h = Homography::from_rows([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]);
        assert!(h.inverse().is_none());
        assert!(Homography(Matrix3::zeros()).inverse().is_none());
    }

    #[test]
    fn normalized_sets_h33_or_unit_norm() {
        let h = Homography(Matrix3::identity() * 4.0).normalized();
        assert_eq!(h, Homography::identity());
        let at_infinity =
            Homography::from_rows([[0.0, 3.0, 0.0], [4.0, 0.0, 0.0], [0.0, 0.0, 0.0]]).normalized();
        assert!((at_infinity.0.norm() - 1.0).abs() < 1e-15);
        assert_eq!(
            Homography(Matrix3::zeros()).normalized().0,
            Matrix3::zeros()
        );
    }

    #[test]
    fn too_few_or_mismatched_points() {
        let four = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(Homography::from_correspondences(&four[..3], &four[..3]).is_none());
        assert!(Homography::from_correspondences(&four, &four[..3]).is_none());
        let coincident = [[1.0, 1.0]; 4];
        assert!(Homography::from_correspondences(&coincident, &four).is_none());
        let mut nan = four;
        nan[2][0] = f64::NAN;
        assert!(Homography::from_correspondences(&nan, &four).is_none());
    }

    #[test]
    fn three_collinear_of_four_is_degenerate() {
        let src = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
        let dst = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
        assert!(Homography::from_correspondences(&src, &dst).is_none());
    }

    #[test]
    fn image_from_plane_agrees_with_projection() {
        let camera = crate::ZoomLens {
            k1_wide: 0.0,
            principal_offset_px: [6.0, -4.0],
            ..crate::ZoomLens::default()
        }
        .camera(3.0, 768, 432);
        let mount = PtzMount {
            position_in_world: Point3::new(0.3, -0.5, 1.1),
            heading_rad: 0.15,
        };
        let camera_from_world = mount
            .world_from_camera(PanTilt::from_deg(-8.0, 12.0))
            .inverse();
        // A gauge face on the wall y = 2.5 m, seen obliquely; plane axes u right, v up.
        let origin_in_world = Point3::new(0.0, 2.5, 1.6);
        let axis_u = Vector3::new(0.98, -0.2, 0.0).normalize();
        let axis_v = Vector3::z();
        let image_from_gauge =
            image_from_plane(&camera, &camera_from_world, origin_in_world, axis_u, axis_v);
        for u in [-0.1, 0.0, 0.07] {
            for v in [-0.05, 0.0, 0.12] {
                let point_in_world = origin_in_world + axis_u * u + axis_v * v;
                let expected = camera
                    .pixel_from_camera((camera_from_world * point_in_world).coords)
                    .unwrap();
                let got = image_from_gauge.apply([u, v]).unwrap();
                assert!(close(got, expected, 1e-9), "{got:?} vs {expected:?}");
            }
        }
    }

    #[test]
    fn recovers_from_twenty_noisy_points() {
        let truth = Homography::from_rows([
            [0.9, 0.08, 40.0],
            [-0.05, 1.1, 12.0],
            [1.5e-4, -2.0e-4, 1.0],
        ]);
        let mut rng = SplitMix64(7);
        let mut src = Vec::new();
        let mut dst = Vec::new();
        for _ in 0..20 {
            let p = [rng.next_f64() * 768.0, rng.next_f64() * 432.0];
            let q = truth.apply(p).unwrap();
            src.push(p);
            dst.push([q[0] + rng.next_f64() - 0.5, q[1] + rng.next_f64() - 0.5]);
        }
        let h = Homography::from_correspondences(&src, &dst).unwrap();
        for p in [[0.0, 0.0], [768.0, 432.0], [384.0, 216.0], [100.0, 400.0]] {
            let (a, b) = (h.apply(p).unwrap(), truth.apply(p).unwrap());
            assert!(close(a, b, 1.0), "{a:?} vs {b:?}");
        }
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn apply_inverse_round_trip(h in homography_strategy(), p in point_strategy()) {
            let q = h.apply(p).unwrap();
            let back = h.inverse().unwrap().apply(q).unwrap();
            prop_assert!(close(back, p, 1e-8), "{back:?} vs {p:?}");
            let identity = h.compose(&h.inverse().unwrap()).normalized();
            prop_assert!((identity.0 - Matrix3::identity()).norm() < 1e-9);
        }

        #[test]
        fn compose_is_associative_and_matches_apply(
            a in homography_strategy(),
            b in homography_strategy(),
            c in homography_strategy(),
            p in point_strategy(),
        ) {
            let left = a.compose(&b).compose(&c);
            let right = a.compose(&b.compose(&c));
            let sequential = b.apply(c.apply(p).unwrap()).and_then(|q| a.apply(q));
            let (l, r) = (left.apply(p), right.apply(p));
            prop_assume!(sequential.is_some());
            let s = sequential.unwrap();
            let tolerance = 1e-9 * (1.0 + s[0].abs() + s[1].abs());
            prop_assert!(close(l.unwrap(), s, tolerance), "{l:?} vs {s:?}");
            prop_assert!(close(r.unwrap(), s, tolerance), "{r:?} vs {s:?}");
        }

        #[test]
        fn recovers_exact_homography_from_four_points(
            h in homography_strategy(),
            corners in prop::array::uniform4(point_strategy()),
        ) {
            let src = corners;
            // Random quadrilaterals may be nearly degenerate; keep the well-spread ones.
            let area2 = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
                ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs()
            };
            let min_area = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
                .iter()
                .map(|&(i, j, k)| area2(src[i], src[j], src[k]))
                .fold(f64::INFINITY, f64::min);
            prop_assume!(min_area > 2000.0);
            let dst: Vec<[f64; 2]> = src.iter().map(|&p| h.apply(p).unwrap()).collect();
            let estimate = Homography::from_correspondences(&src, &dst).unwrap();
            prop_assert!((estimate.0 - h.normalized().0).norm() < 1e-6 * h.normalized().0.norm(),
                "{estimate:?} vs {h:?}");
            for p in [[0.0, 0.0], [768.0, 432.0], [384.0, 216.0]] {
                prop_assert!(close(estimate.apply(p).unwrap(), h.apply(p).unwrap(), 1e-6));
            }
        }

        #[test]
        fn recovers_homography_from_twenty_noisy_points(
            h in homography_strategy(),
            seed in any::<u64>(),
        ) {
            let mut rng = SplitMix64(seed);
            let noise_px = 0.3;
            let mut src = Vec::new();
            let mut dst = Vec::new();
            for _ in 0..20 {
                let p = [rng.next_f64() * 768.0, rng.next_f64() * 432.0];
                let q = h.apply(p).unwrap();
                src.push(p);
                dst.push([
                    q[0] + noise_px * (2.0 * rng.next_f64() - 1.0),
                    q[1] + noise_px * (2.0 * rng.next_f64() - 1.0),
                ]);
            }
            let estimate = Homography::from_correspondences(&src, &dst).unwrap();
            for p in [[100.0, 100.0], [668.0, 332.0], [384.0, 216.0], [100.0, 332.0]] {
                let (a, b) = (estimate.apply(p).unwrap(), h.apply(p).unwrap());
                prop_assert!(close(a, b, 1.0), "{a:?} vs {b:?}");
            }
        }
    }
}
