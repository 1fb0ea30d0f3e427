//! The pan-tilt head and its pose in the world.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;

/// The two joint angles of a pan-tilt head, in radians.
///
/// Pan is about the head's vertical axis, positive turning right (clockwise seen from above);
/// tilt is about the panned head's horizontal axis, positive looking up. `(0, 0)` looks along
/// the head's base heading, level.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PanTilt {
    /// Pan angle in radians; positive turns the camera right.
    pub pan_rad: f64,
    /// Tilt angle in radians; positive looks up.
    pub tilt_rad: f64,
}

impl PanTilt {
    /// A pose from angles in degrees (for configuration and display edges only).
    pub fn from_deg(pan_deg: f64, tilt_deg: f64) -> PanTilt {
        PanTilt {
            pan_rad: pan_deg.to_radians(),
            tilt_rad: tilt_deg.to_radians(),
        }
    }

    /// The pan angle in degrees.
    pub fn pan_deg(&self) -> f64 {
        self.pan_rad.to_degrees()
    }

    /// The tilt angle in degrees.
    pub fn tilt_deg(&self) -> f64 {
        self.tilt_rad.to_degrees()
    }
}

/// Where a pan-tilt head sits in the world and which way its base faces.
///
/// World frame: X right along the wall as the robot faces it, Y forward (toward the wall),
/// Z up, metres. At `pan = tilt = 0` and `heading_rad = 0` the optical axis (camera z) is
/// world +Y, camera x is world +X and camera y is world -Z. The optical centre is taken to be
/// at the mount point.
///
/// ```
/// use gaugebot_geometry::{PanTilt, PtzMount};
/// use nalgebra::{Point3, Vector3};
///
/// let mount = PtzMount { position_in_world: Point3::new(0.0, 0.0, 1.2), heading_rad: 0.0 };
/// let gauge_in_world = Point3::new(0.5, 2.0, 1.5);
/// let pose = mount.pan_tilt_toward(gauge_in_world);
/// assert!(pose.pan_rad > 0.0 && pose.tilt_rad > 0.0); // right and up
/// let camera_from_world = mount.world_from_camera(pose).inverse();
/// let gauge_in_camera = camera_from_world * gauge_in_world;
/// assert!(gauge_in_camera.x.abs() < 1e-12 && gauge_in_camera.y.abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PtzMount {
    /// The head's mount point (= optical centre) in the world frame, metres.
    /// Serialised as `[x, y, z]`.
    #[serde(with = "point3_as_array")]
    pub position_in_world: Point3<f64>,
    /// Rotation of the head's base about world Z, radians: 0 looks along +Y, positive turns
    /// right (toward +X), the same sense as pan.
    pub heading_rad: f64,
}

impl Default for PtzMount {
    /// At the world origin, facing +Y.
    fn default() -> Self {
        PtzMount {
            position_in_world: Point3::origin(),
            heading_rad: 0.0,
        }
    }
}

impl PtzMount {
    /// The camera's pose in the world at a pan-tilt pose: maps points in the camera frame
    /// (x right, y down, z forward) to the world frame.
    ///
    /// The rotation is `Rz(-(heading + pan)) · Rx(tilt) · Rx(-π/2)`: the fixed `Rx(-π/2)`
    /// turns the camera frame into the level head frame, tilt turns about the head's
    /// horizontal axis, then pan (and the base heading) about the vertical.
    pub fn world_from_camera(&self, pose: PanTilt) -> Isometry3<f64> {
        let yaw =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -(self.heading_rad + pose.pan_rad));
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pose.tilt_rad - FRAC_PI_2);
        Isometry3::from_parts(
            Translation3::from(self.position_in_world.coords),
            yaw * pitch,
        )
    }

    /// The unit direction of the optical axis in the world frame at a pose:
    /// `(cos t sin a, cos t cos a, sin t)` with `a = heading + pan`, `t = tilt`.
    pub fn optical_axis_in_world(&self, pose: PanTilt) -> Vector3<f64> {
        self.world_from_camera(pose).rotation * Vector3::z()
    }

    /// The pan/tilt that points the optical axis along a world direction.
    ///
    /// Pan is wrapped to `(-π, π]`, tilt is in `[-π/2, π/2]`. For a vertical direction the
    /// pan is arbitrary and returned as the one facing world +Y.
    pub fn pan_tilt_along(&self, direction_in_world: Vector3<f64>) -> PanTilt {
        let d = direction_in_world;
        let azimuth_rad = d.x.atan2(d.y);
        PanTilt {
            pan_rad: wrap_angle_rad(azimuth_rad - self.heading_rad),
            tilt_rad: d.z.atan2(d.x.hypot(d.y)),
        }
    }

    /// The pan/tilt that points the optical axis at a world point.
    ///
    /// A target at the mount point itself gives `pan = -heading` (wrapped), `tilt = 0`.
    pub fn pan_tilt_toward(&self, target_in_world: Point3<f64>) -> PanTilt {
        self.pan_tilt_along(target_in_world - self.position_in_world)
    }

    /// The exact pan/tilt pose that brings what `camera` sees at `pixel` (while at `pose`)
    /// to the principal point. Unlike the first-order
    /// [`PinholeCamera::pan_tilt_offset_to_pixel`] this accounts for the current tilt and
    /// lens distortion exactly; the returned pose is absolute.
    pub fn pan_tilt_toward_pixel(
        &self,
        pose: PanTilt,
        camera: &PinholeCamera,
        pixel: [f64; 2],
    ) -> PanTilt {
        let ray_in_world = self.world_from_camera(pose).rotation * camera.ray_from_pixel(pixel);
        self.pan_tilt_along(ray_in_world)
    }
}

/// Wraps an angle to `(-π, π]`.
fn wrap_angle_rad(angle_rad: f64) -> f64 {
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    if wrapped == -PI { PI } else { wrapped }
}

/// Serde for a `Point3<f64>` as a plain `[x, y, z]` array (readable in TOML and JSON, and
/// no dependency on nalgebra's serde feature).
mod point3_as_array {
    use nalgebra::Point3;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(point: &Point3<f64>, serializer: S) -> Result<S::Ok, S::Error> {
        [point.x, point.y, point.z].serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Point3<f64>, D::Error> {
        <[f64; 3]>::deserialize(deserializer).map(Point3::from)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ZoomLens;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    /// One step of the paper's alignment: turn the head by the offsets for `pixel`; the
    /// new pose and where `target_in_world` then appears.
    fn paper_step(
        camera: &PinholeCamera,
        mount: &PtzMount,
        pose: PanTilt,
        target_in_world: Point3<f64>,
        pixel: [f64; 2],
    ) -> (PanTilt, [f64; 2]) {
        let (dpan, dtilt) = camera.pan_tilt_offset_to_pixel(pixel);
        let moved = PanTilt {
            pan_rad: pose.pan_rad + dpan,
            tilt_rad: pose.tilt_rad + dtilt,
        };
        let target_in_camera = mount.world_from_camera(moved).inverse() * target_in_world;
        (
            moved,
            camera.pixel_from_camera(target_in_camera.coords).unwrap(),
        )
    }

    fn config() -> Config {
        Config {
            cases: 256,
            rng_seed: RngSeed::Fixed(0x70_74_7a),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn assert_close(a: Vector3<f64>, b: Vector3<f64>) {
        assert!((a - b).norm() < 1e-12, "{a:?} != {b:?}");
    }

    #[test]
    fn home_pose_axes() {
        let mount = PtzMount {
            position_in_world: Point3::new(1.0, 2.0, 3.0),
            heading_rad: 0.0,
        };
        let world_from_camera = mount.world_from_camera(PanTilt::default());
        assert_close(world_from_camera * Vector3::z(), Vector3::y());
        assert_close(world_from_camera * Vector3::y(), -Vector3::z());
        assert_close(world_from_camera * Vector3::x(), Vector3::x());
        let centre = world_from_camera * Point3::origin();
        assert_close(centre.coords, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn positive_pan_turns_right_positive_tilt_looks_up() {
        let mount = PtzMount::default();
        let right = mount.optical_axis_in_world(PanTilt::from_deg(10.0, 0.0));
        assert!(right.x > 0.1 && right.z.abs() < 1e-15);
        let up = mount.optical_axis_in_world(PanTilt::from_deg(0.0, 10.0));
        assert!(up.z > 0.1 && up.x.abs() < 1e-15);
        assert_close(
            mount.optical_axis_in_world(PanTilt::from_deg(90.0, 0.0)),
            Vector3::x(),
        );
        assert_close(
            mount.optical_axis_in_world(PanTilt::from_deg(0.0, 90.0)),
            Vector3::z(),
        );
    }

    #[test]
    fn tilt_keeps_camera_x_horizontal() {
        let mount = PtzMount::default();
        let world_from_camera = mount.world_from_camera(PanTilt::from_deg(30.0, 40.0));
        let camera_x = world_from_camera * Vector3::x();
        assert!(camera_x.z.abs() < 1e-15);
        // Image down (camera y) still points downward in the world.
        assert!((world_from_camera * Vector3::y()).z < 0.0);
    }

    #[test]
    fn heading_adds_to_pan() {
        let turned = PtzMount {
            position_in_world: Point3::origin(),
            heading_rad: 0.3,
        };
        let straight = PtzMount::default();
        let a = turned.world_from_camera(PanTilt {
            pan_rad: 0.2,
            tilt_rad: 0.1,
        });
        let b = straight.world_from_camera(PanTilt {
            pan_rad: 0.5,
            tilt_rad: 0.1,
        });
        assert!((a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn degrees_are_only_at_the_edges() {
        let pose = PanTilt::from_deg(90.0, -45.0);
        assert!((pose.pan_rad - FRAC_PI_2).abs() < 1e-15);
        assert!((pose.tilt_deg() + 45.0).abs() < 1e-12);
        assert!((pose.pan_deg() - 90.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_angle() {
        assert!((wrap_angle_rad(3.0 * PI / 2.0) + FRAC_PI_2).abs() < 1e-12);
        assert_eq!(wrap_angle_rad(PI), PI);
        assert_eq!(wrap_angle_rad(-PI), PI);
        assert_eq!(wrap_angle_rad(0.25), 0.25);
    }

    #[test]
    fn pan_tilt_toward_the_mount_point_is_level() {
        let mount = PtzMount {
            position_in_world: Point3::new(0.0, 0.0, 1.0),
            heading_rad: 0.0,
        };
        assert_eq!(
            mount.pan_tilt_toward(mount.position_in_world),
            PanTilt::default()
        );
    }

    /// The paper's offsets are exact when the head is level and the pixel is on the centre row.
    #[test]
    fn paper_offset_exact_on_centre_row_when_level() {
        let camera = PinholeCamera::ideal(768, 432, 593.0);
        let mount = PtzMount::default();
        let pose = PanTilt {
            pan_rad: 0.4,
            tilt_rad: 0.0,
        };
        let pixel = [700.0, 216.0];
        let target_in_world =
            mount.world_from_camera(pose) * Point3::from(camera.ray_from_pixel(pixel) * 3.0);
        let (_, seen) = paper_step(&camera, &mount, pose, target_in_world, pixel);
        assert!((seen[0] - 384.0).abs() < 1e-9 && (seen[1] - 216.0).abs() < 1e-9);
    }

    /// ... and exact on the centre column at any tilt.
    #[test]
    fn paper_offset_exact_on_centre_column() {
        let camera = PinholeCamera::ideal(768, 432, 593.0);
        let mount = PtzMount::default();
        for tilt_deg in [-50.0, -10.0, 0.0, 25.0, 60.0] {
            let pose = PanTilt::from_deg(-20.0, tilt_deg);
            let pixel = [384.0, 30.0];
            let target_in_world =
                mount.world_from_camera(pose) * Point3::from(camera.ray_from_pixel(pixel) * 3.0);
            let (_, seen) = paper_step(&camera, &mount, pose, target_in_world, pixel);
            assert!(
                (seen[0] - 384.0).abs() < 1e-9 && (seen[1] - 216.0).abs() < 1e-9,
                "{seen:?}"
            );
        }
    }

    proptest! {
        #![proptest_config(config())]

        #[test]
        fn pan_tilt_toward_puts_target_on_axis(
            mount_xyz in prop::array::uniform3(-3.0..3.0f64),
            target_xyz in prop::array::uniform3(-10.0..10.0f64),
            heading_rad in -PI..PI,
        ) {
            let mount = PtzMount { position_in_world: Point3::from(mount_xyz), heading_rad };
            let target_in_world = Point3::from(target_xyz);
            let distance = (target_in_world - mount.position_in_world).norm();
            prop_assume!(distance > 0.1);
            let pose = mount.pan_tilt_toward(target_in_world);
            prop_assert!(pose.pan_rad > -PI && pose.pan_rad <= PI);
            let target_in_camera = mount.world_from_camera(pose).inverse() * target_in_world;
            prop_assert!(target_in_camera.x.abs() < 1e-9 && target_in_camera.y.abs() < 1e-9);
            prop_assert!((target_in_camera.z - distance).abs() < 1e-9);
        }

        /// The paper's first-order offsets, applied repeatedly (visual servoing), centre any
        /// pixel: each step shrinks the error by roughly `1 - cos(tilt)`.
        #[test]
        fn paper_offsets_converge_to_principal_point(
            u in 0.0..768.0f64,
            v in 0.0..432.0f64,
            pan_rad in -1.0..1.0f64,
            tilt_rad in -0.6..0.6f64,
            zoom in 1.0..20.0f64,
            depth in 0.5..10.0f64,
        ) {
            let camera = ZoomLens::default().camera(zoom, 768, 432);
            let mount = PtzMount { position_in_world: Point3::new(0.0, 0.0, 1.0), heading_rad: 0.2 };
            let mut pose = PanTilt { pan_rad, tilt_rad };
            let target_in_world = mount.world_from_camera(pose) * Point3::from(camera.ray_from_pixel([u, v]) * depth);
            let centre = camera.principal_point_px;
            let initial_error = (u - centre[0]).hypot(v - centre[1]);
            let mut errors = Vec::new();
            let mut pixel = [u, v];
            for _ in 0..20 {
                (pose, pixel) = paper_step(&camera, &mount, pose, target_in_world, pixel);
                errors.push((pixel[0] - centre[0]).hypot(pixel[1] - centre[1]));
            }
            prop_assert!(errors[0] <= 0.5 * initial_error + 1e-9, "{initial_error} -> {errors:?}");
            prop_assert!(errors[19] < 1e-3, "{errors:?}");
        }

        /// The exact pose centres the pixel in one move, with distortion and any tilt.
        #[test]
        fn pan_tilt_toward_pixel_is_exact(
            u in 0.0..768.0f64,
            v in 0.0..432.0f64,
            pan_rad in -1.0..1.0f64,
            tilt_rad in -0.8..0.8f64,
            zoom in 1.0..20.0f64,
        ) {
            let camera = ZoomLens::default().camera(zoom, 768, 432);
            let mount = PtzMount { position_in_world: Point3::new(0.5, -1.0, 1.0), heading_rad: -0.3 };
            let pose = PanTilt { pan_rad, tilt_rad };
            let target_in_world = mount.world_from_camera(pose) * Point3::from(camera.ray_from_pixel([u, v]) * 4.0);
            let centred = mount.pan_tilt_toward_pixel(pose, &camera, [u, v]);
            let target_in_camera = mount.world_from_camera(centred).inverse() * target_in_world;
            let seen = camera.pixel_from_camera(target_in_camera.coords).unwrap();
            let centre = camera.principal_point_px;
            prop_assert!((seen[0] - centre[0]).abs() < 1e-6 && (seen[1] - centre[1]).abs() < 1e-6);
        }
    }
}
