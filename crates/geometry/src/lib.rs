//! Camera and plane geometry for gaugebot: the pan-tilt-zoom camera of the inspection robot
//! and the homographies between a gauge face and the image.
//!
//! # Main types
//!
//! - [`PinholeCamera`] with [`RadialDistortion`]: projects camera-frame points to pixels and
//!   pixels back to rays.
//! - [`ZoomLens`]: a 20× block camera's lens and sensor; gives the [`PinholeCamera`] at a
//!   zoom factor.
//! - [`PtzMount`] and [`PanTilt`]: where the head is and where it looks; the camera pose
//!   `world_from_camera` and the pose that points at a target.
//! - [`Homography`] and [`image_from_plane`]: plane projective transforms, estimated from
//!   point correspondences or built from a camera pose.
//!
//! # Conventions
//!
//! These hold everywhere in gaugebot.
//!
//! - **Pixels** are continuous coordinates `[x, y]`, x right, y down. Pixel `(i, j)` covers
//!   `[i, i+1) × [j, j+1)`; its centre is `(i + 0.5, j + 0.5)`, and the centre of a
//!   `w × h` image is `(w/2, h/2)`.
//! - **Camera frame** (OpenCV): x right, y down, z forward along the optical axis.
//!   Normalised coordinates are `(X/Z, Y/Z)`.
//! - **World frame**: X right along the wall as the robot faces it, Y forward (from the robot
//!   toward the wall), Z up; metres.
//! - **Pan-tilt head**: at `pan = tilt = 0` the optical axis is the head's base heading
//!   (world +Y when `heading_rad = 0`), camera x is world +X and camera y is world -Z.
//!   Positive pan turns the camera right (toward +X, clockwise seen from above); positive
//!   tilt looks up. Pan is about the head's vertical axis, tilt about the panned head's
//!   horizontal axis (two gimbals, pan outermost). The optical centre is at the mount point.
//! - **Units**: SI units and radians inside, with the unit in the name (`pan_rad`,
//!   `focal_length_px`, `focal_min_mm`); degrees (`_deg`) only at the edges.
//! - **Transforms** are named `a_from_b` (they map b coordinates to a coordinates) and
//!   compose right to left: `a_from_c = a_from_b * b_from_c`, or
//!   `a_from_b.compose(&b_from_c)` for [`Homography`].
//! - "No answer" (a point behind the camera, a degenerate homography) is `None`.
//!
//! # Example
//!
//! Point the camera at a gauge on the wall, find where it appears, and map the gauge face
//! into the image.
//!
//! ```
//! use gaugebot_geometry::{image_from_plane, PtzMount, ZoomLens};
//! use nalgebra::{Point3, Vector3};
//!
//! let lens = ZoomLens::default();
//! let camera = lens.camera(4.0, 768, 432);
//! let mount = PtzMount { position_in_world: Point3::new(0.0, 0.0, 1.2), heading_rad: 0.0 };
//!
//! // A gauge 3 m ahead, 40 cm to the right and 30 cm above the camera.
//! let gauge_centre_in_world = Point3::new(0.4, 3.0, 1.5);
//! let pose = mount.pan_tilt_toward(gauge_centre_in_world);
//! assert!(pose.pan_rad > 0.0 && pose.tilt_rad > 0.0);
//!
//! let world_from_camera = mount.world_from_camera(pose);
//! let camera_from_world = world_from_camera.inverse();
//! let centre_in_camera = camera_from_world * gauge_centre_in_world;
//! let centre_in_image = camera.pixel_from_camera(centre_in_camera.coords).unwrap();
//! assert!((centre_in_image[0] - 384.0).abs() < 1e-9); // on the optical axis
//! assert!((centre_in_image[1] - 216.0).abs() < 1e-9);
//!
//! // The gauge face, 10 cm in radius, in its own plane: u right, v up (metres).
//! let image_from_face = image_from_plane(
//!     &camera,
//!     &camera_from_world,
//!     gauge_centre_in_world,
//!     Vector3::x(),
//!     Vector3::z(),
//! );
//! let rim_in_image = image_from_face.apply([0.1, 0.0]).unwrap();
//! assert!(rim_in_image[0] > centre_in_image[0]); // right of the centre
//!
//! // And back: a gauge found at a pixel is centred by these pan/tilt offsets.
//! let (pan_offset_rad, tilt_offset_rad) = camera.pan_tilt_offset_to_pixel(rim_in_image);
//! assert!(pan_offset_rad > 0.0 && tilt_offset_rad.abs() < 0.01);
//! ```

#![cfg_attr(test, allow(clippy::unwrap_used))]

mod camera;
mod homography;
mod lens;
mod mount;

pub use camera::{PinholeCamera, RadialDistortion};
pub use homography::{Homography, RayMap, image_from_plane};
pub use lens::ZoomLens;
pub use mount::{PanTilt, PtzMount};
