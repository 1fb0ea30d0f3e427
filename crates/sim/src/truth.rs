//! Exact ground truth for a rendered frame, computed from the same geometry the renderer
//! traced: where each gauge's pivot and dial fall in the image, how much of the dial is
//! visible, and the homography from front-view face pixels to image pixels.

use gaugebot_geometry::Homography;
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::lighting::LightingScene;
use crate::render::{CameraRig, PreparedScene, Role};
use crate::scene::Scene;
use crate::shape::Ray;

/// Side of the front-view face frame that `image_from_face` maps from, pixels (the size
/// `gaugebot render face` draws by default).
pub const FACE_SIZE_PX: u32 = 512;

/// Ground truth of one gauge in one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaugeTruth {
    /// Gauge type name.
    pub gauge_type: String,
    /// Bounding box of the visible part of the dial, `[x, y, w, h]` in image pixels.
    pub bbox_px: [f64; 4],
    /// Image position of the pointer pivot (with lens distortion).
    pub center_px: [f64; 2],
    /// Value the gauge indicates.
    pub value: f64,
    /// Share of the dial's area that is inside the image and not hidden, 0..1.
    pub visible_fraction: f64,
    /// Share of the dial's area hidden by a placed occluder, 0..1.
    pub occluded_fraction: f64,
    /// Homography from front-view face pixels (a [`FACE_SIZE_PX`] square front view, pivot
    /// at its centre) to image pixels, rows of a 3x3 matrix. Exact without lens distortion;
    /// otherwise the least-squares fit over the dial, see `image_from_face_rms_px`.
    pub image_from_face: [[f64; 3]; 3],
    /// RMS distance between the homography and the true (distorted) projection over the
    /// dial, pixels.
    pub image_from_face_rms_px: f64,
    /// Side of the face frame the homography maps from, pixels.
    pub face_size_px: u32,
    /// Pointer angle, degrees clockwise from 12 o'clock on the dial.
    pub pointer_angle_deg: f64,
    /// Bounding box of the whole housing (bezel included) as projected, clipped to the image.
    pub housing_bbox_px: [f64; 4],
    /// Distance from the camera to the pivot, metres.
    pub distance_m: f64,
    /// Angle between the dial's normal and the direction to the camera, degrees.
    pub view_angle_deg: f64,
}

/// The camera's state for one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraTruth {
    /// Pan, degrees (positive right).
    pub pan_deg: f64,
    /// Tilt, degrees (positive up).
    pub tilt_deg: f64,
    /// Optical zoom factor.
    pub zoom: f64,
    /// Focal length, millimetres.
    pub focal_length_mm: f64,
    /// Focal length, pixels of the output image.
    pub focal_length_px: f64,
    /// Principal point, pixels.
    pub principal_point_px: [f64; 2],
    /// Radial distortion coefficients `[k1, k2]`.
    pub distortion: [f64; 2],
    /// Pan-tilt head position, world metres.
    pub mount_position_m: [f64; 3],
    /// Heading of the head's base, degrees.
    pub mount_heading_deg: f64,
    /// Image size `[width, height]`, pixels.
    pub image_size_px: [u32; 2],
}

/// Ground truth of one image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTruth {
    /// Seed that made the image.
    pub seed: u64,
    /// Lighting scene.
    pub lighting: LightingScene,
    /// Camera.
    pub camera: CameraTruth,
    /// Every gauge with any visible part, in scene order.
    pub gauges: Vec<GaugeTruth>,
}

/// Rings and spokes of the polar grid over the dial used to measure visibility.
const VIS_RINGS: usize = 12;
const VIS_SPOKES: usize = 256;

/// Computes the ground truth of `scene` seen through `rig`.
pub fn frame_truth(
    scene: &Scene,
    prepared: &PreparedScene,
    rig: &CameraRig,
    seed: u64,
) -> FrameTruth {
    let camera = rig.camera();
    let world_from_camera = rig.world_from_camera();
    let camera_from_world = world_from_camera.inverse();
    let eye = Point3::from(world_from_camera.translation.vector);
    let (w, h) = (rig.width_px as f64, rig.height_px as f64);
    let project = |p: Point3<f64>| camera.pixel_from_camera((camera_from_world * p).coords);
    let in_image = |q: [f64; 2]| q[0] >= 0.0 && q[1] >= 0.0 && q[0] < w && q[1] < h;

    let mut gauges = Vec::new();
    for (g, gauge) in scene.gauges.iter().enumerate() {
        let spec = &gauge.spec;
        let frame = gauge.frame();
        let r_mm = spec.dial_diameter_mm / 2.0;
        let Some(center_px) = project(frame.pivot) else {
            continue;
        };
        // Visibility over an equal-area polar grid (ring radii ~ sqrt), rim included.
        let mut visible = 0usize;
        let mut occluded = 0usize;
        let mut total = 0usize;
        let mut bbox = Bbox::default();
        for ring in 0..=VIS_RINGS {
            let r = r_mm * ((ring as f64 + 0.5) / (VIS_RINGS as f64 + 0.5)).sqrt();
            let r = if ring == VIS_RINGS { r_mm } else { r };
            for spoke in 0..VIS_SPOKES {
                let a = spoke as f64 / VIS_SPOKES as f64 * std::f64::consts::TAU;
                let p = frame.world_from_face_mm(r * a.sin(), -r * a.cos(), 0.0);
                let is_rim = ring == VIS_RINGS;
                if !is_rim {
                    total += 1;
                }
                let Some(q) = project(p) else { continue };
                if !in_image(q) {
                    continue;
                }
                match blocker(prepared, eye, p, g) {
                    None => {
                        if !is_rim {
                            visible += 1;
                        }
                        bbox.add(q);
                    }
                    Some(Role::Object(o)) if scene.objects[o].occludes_gauge == Some(g) => {
                        if !is_rim {
                            occluded += 1;
                        }
                    }
                    Some(_) => {}
                }
            }
        }
        if visible == 0 {
            continue;
        }
        let mut housing = Bbox::default();
        let r_out = spec.housing_extent_mm() / 2.0;
        for spoke in 0..VIS_SPOKES {
            let a = spoke as f64 / VIS_SPOKES as f64 * std::f64::consts::TAU;
            let (s, c) = a.sin_cos();
            let (x, y) = if spec.housing.shape == gaugebot_gauge::spec::HousingShape::Square {
                let k = r_out / s.abs().max(c.abs());
                (k * s, -k * c)
            } else {
                (r_out * s, -r_out * c)
            };
            for z in [spec.housing.depth_mm, 0.0] {
                if let Some(q) = project(frame.world_from_face_mm(x, y, z)) {
                    housing.add([q[0].clamp(0.0, w), q[1].clamp(0.0, h)]);
                }
            }
        }
        let (image_from_face, rms) = fit_image_from_face(scene, g, &project);
        let to_camera = (eye - frame.pivot).normalize();
        gauges.push(GaugeTruth {
            gauge_type: spec.name.clone(),
            bbox_px: bbox.xywh(),
            center_px,
            value: gauge.value,
            visible_fraction: visible as f64 / total as f64,
            occluded_fraction: occluded as f64 / total as f64,
            image_from_face: image_from_face
                .map(|h| h.to_rows())
                .unwrap_or([[0.0; 3]; 3]),
            image_from_face_rms_px: rms,
            face_size_px: FACE_SIZE_PX,
            pointer_angle_deg: spec.angle_from_value(gauge.value).unwrap_or(f64::NAN),
            housing_bbox_px: housing.xywh(),
            distance_m: (eye - frame.pivot).norm(),
            view_angle_deg: to_camera.dot(&frame.n).clamp(-1.0, 1.0).acos().to_degrees(),
        });
    }
    let pose = rig.pose;
    FrameTruth {
        seed,
        lighting: scene.lighting.scene,
        camera: CameraTruth {
            pan_deg: pose.pan_rad.to_degrees(),
            tilt_deg: pose.tilt_rad.to_degrees(),
            zoom: rig.zoom,
            focal_length_mm: rig.lens.focal_length_mm(rig.zoom),
            focal_length_px: camera.focal_length_px,
            principal_point_px: camera.principal_point_px,
            distortion: [camera.distortion.k1, camera.distortion.k2],
            mount_position_m: rig.mount.position_in_world.coords.into(),
            mount_heading_deg: rig.mount.heading_rad.to_degrees(),
            image_size_px: [rig.width_px, rig.height_px],
        },
        gauges,
    }
}

/// What hides `target` (a point on gauge `g`'s dial) from `eye`: `None` if nothing does.
/// The gauge's own parts (pointer, glass, bezel) do not count: the dial is where the
/// gauge is, and a bezel that hides its rim at a steep angle is part of the gauge.
fn blocker(
    prepared: &PreparedScene,
    eye: Point3<f64>,
    target: Point3<f64>,
    g: usize,
) -> Option<Role> {
    let to = target - eye;
    let dist = to.norm();
    let ray = Ray {
        origin: eye,
        dir: to / dist,
    };
    let limit = dist - 1e-4;
    prepared
        .prims
        .iter()
        .filter(|p| p.role.gauge() != Some(g))
        .filter_map(|p| {
            p.shape
                .intersect(&ray, 1e-6, limit)
                .map(|hit| (hit.t, p.role))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, role)| role)
}

/// Least-squares homography from face-frame pixels to (distorted) image pixels over a grid
/// on the dial, with the pivot weighted so that it maps within a small fraction of a pixel.
fn fit_image_from_face(
    scene: &Scene,
    g: usize,
    project: &dyn Fn(Point3<f64>) -> Option<[f64; 2]>,
) -> (Option<Homography>, f64) {
    let gauge = &scene.gauges[g];
    let spec = &gauge.spec;
    let frame = gauge.frame();
    let face = spec.face_frame(FACE_SIZE_PX);
    let r_mm = spec.dial_diameter_mm / 2.0;
    let mut src = Vec::new();
    let mut dst = Vec::new();
    let mut push = |x_mm: f64, y_mm: f64, copies: usize| {
        if let Some(q) = project(frame.world_from_face_mm(x_mm, y_mm, 0.0)) {
            for _ in 0..copies {
                src.push(face.px_from_mm(x_mm, y_mm));
                dst.push(q);
            }
        }
    };
    push(0.0, 0.0, 25);
    for ring in 1..=6 {
        let r = r_mm * ring as f64 / 6.0;
        for spoke in 0..24 {
            let a = spoke as f64 / 24.0 * std::f64::consts::TAU;
            push(r * a.sin(), -r * a.cos(), 1);
        }
    }
    let h = Homography::from_correspondences(&src, &dst);
    let rms = match &h {
        Some(h) => {
            let errs: Vec<f64> = src
                .iter()
                .zip(&dst)
                .filter_map(|(s, d)| h.apply(*s).map(|p| (p[0] - d[0]).hypot(p[1] - d[1])))
                .collect();
            (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt()
        }
        None => f64::NAN,
    };
    (h, rms)
}

#[derive(Debug, Clone, Copy)]
struct Bbox {
    min: [f64; 2],
    max: [f64; 2],
}

impl Default for Bbox {
    fn default() -> Self {
        Bbox {
            min: [f64::INFINITY; 2],
            max: [f64::NEG_INFINITY; 2],
        }
    }
}

impl Bbox {
    fn add(&mut self, q: [f64; 2]) {
        for (i, v) in q.into_iter().enumerate() {
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
        }
    }

    fn xywh(&self) -> [f64; 4] {
        if self.min[0] > self.max[0] {
            return [0.0; 4];
        }
        [
            self.min[0],
            self.min[1],
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
        ]
    }
}
