//! Scenes from a seed: a wall, a cabinet front or a pipe rack with clutter, a gauge placed
//! at 1.1-1.5 m, the robot parked 1-5 m in front, and the PTZ camera aimed as camera
//! alignment would leave it (a wide view for detection, or a zoomed view for reading).

use gaugebot_gauge::GaugeSpec;
use gaugebot_geometry::{PanTilt, PtzMount, ZoomLens};
use nalgebra::{Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::design::{DesignFamily, GENERIC_GAUGE_TYPE, random_design};
use crate::lighting::{Lighting, LightingScene, rgb_from_temperature};
use crate::render::CameraRig;
use crate::rng::Rng;
use crate::scene::{Material, Pattern, PlacedGauge, Scene, SceneObject};
use crate::sensor::SensorEffects;
use crate::shape::Shape;

/// How much of the dial an occluder hides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Occlusion {
    /// Nothing in front of the dial.
    None,
    /// 5-25 % of the dial hidden (a leaf, a cable, a sticker).
    Slight,
    /// 40-80 % of the dial hidden.
    Serious,
}

impl Occlusion {
    /// Range of the hidden share of the dial aimed at.
    pub fn hidden_range(self) -> (f64, f64) {
        match self {
            Occlusion::None => (0.0, 0.0),
            Occlusion::Slight => (0.05, 0.25),
            Occlusion::Serious => (0.4, 0.8),
        }
    }
}

/// Where the camera looks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum View {
    /// A wide view as the robot sees it after aiming from the map: zoom 1-6, the gauge
    /// anywhere in the frame (or just outside it).
    Wide,
    /// A zoomed view after camera alignment: the dial fills most of the frame, a small
    /// residual offset from the centre remains.
    Zoomed,
    /// An explicit head pose and zoom.
    Manual {
        /// Pan, degrees, positive right.
        pan_deg: f64,
        /// Tilt, degrees, positive up.
        tilt_deg: f64,
        /// Optical zoom factor.
        zoom: f64,
    },
}

/// Which gauge the scene holds.
#[derive(Debug, Clone, PartialEq)]
pub enum GaugeChoice {
    /// A given type.
    Spec(Box<GaugeSpec>),
    /// A random design from one of these families.
    Random(Vec<DesignFamily>),
    /// No gauge (a negative example for detection).
    Nothing,
}

/// What to generate; `None` fields are drawn from the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneRequest {
    /// The gauge.
    pub gauge: GaugeChoice,
    /// Value it indicates.
    pub value: Option<f64>,
    /// Lighting scene.
    pub lighting: Option<LightingScene>,
    /// Occlusion.
    pub occlusion: Option<Occlusion>,
    /// Camera view.
    pub view: View,
    /// Distance from the robot's parking point to the gauge's wall, metres (1-5).
    pub distance_m: Option<f64>,
    /// Height of the gauge's centre above the floor, metres (1.1-1.5).
    pub gauge_height_m: Option<f64>,
    /// Gauge yaw, degrees.
    pub yaw_deg: Option<f64>,
    /// Image size, pixels.
    pub size_px: [u32; 2],
    /// Extra gauges of random designs placed nearby (as on a real panel).
    pub extra_gauges: usize,
    /// The families the extra gauges' designs come from; empty means every family. A
    /// training set gives its own families, so that held-out ones stay out of it.
    pub extra_families: Vec<DesignFamily>,
    /// Round objects that are not gauges (handwheels, rings, discs, indicator lamps) added
    /// beyond the usual clutter: hard negatives for training a detector. They are drawn
    /// from a stream of their own, so a scene with none is the scene it always was.
    pub round_decoys: usize,
}

impl Default for SceneRequest {
    fn default() -> Self {
        SceneRequest {
            gauge: GaugeChoice::Random(DesignFamily::ALL.to_vec()),
            value: None,
            lighting: None,
            occlusion: Some(Occlusion::None),
            view: View::Wide,
            distance_m: None,
            gauge_height_m: None,
            yaw_deg: None,
            size_px: [768, 432],
            extra_gauges: 0,
            extra_families: Vec::new(),
            round_decoys: 0,
        }
    }
}

/// A generated scene with the camera that looks at it.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    /// The scene.
    pub scene: Scene,
    /// The camera.
    pub rig: CameraRig,
    /// Index of the gauge the camera was aimed at, if any.
    pub target: Option<usize>,
}

/// Height of the PTZ head's optical centre on the robot, metres.
const CAMERA_HEIGHT_RANGE_M: (f64, f64) = (0.95, 1.25);

/// Builds the scene and camera for `seed`.
pub fn generate(seed: u64, request: &SceneRequest) -> Generated {
    let mut rng = Rng::derive(seed, 0x5ce7e);
    let lighting_scene = request
        .lighting
        .unwrap_or_else(|| *rng.pick(&LightingScene::ALL));
    let lighting = Lighting::random(lighting_scene, &mut rng);
    let mut distance = request.distance_m.unwrap_or_else(|| rng.range(1.0, 5.0));
    if request.distance_m.is_none() && request.view == View::Zoomed {
        // A small dial (a water meter's sub-dial) can only fill the frame from close by:
        // park where the longest focal length still makes it fill most of the frame.
        if let GaugeChoice::Spec(spec) = &request.gauge {
            let lens = ZoomLens::default();
            let f_max_px = lens
                .camera(lens.max_zoom(), request.size_px[0], request.size_px[1])
                .focal_length_px;
            let reach_m =
                f_max_px * spec.housing_extent_mm() * 1e-3 / (0.8 * request.size_px[1] as f64);
            distance = distance.min(reach_m.max(0.15));
        }
    }
    let height = request
        .gauge_height_m
        .unwrap_or_else(|| rng.range(1.1, 1.5));
    let outdoor = lighting_scene != LightingScene::Indoor;

    let mut objects = Vec::new();
    let setting = rng.below(3);
    // The wall (or cabinet front) plane is at y = wall_y; gauges sit in front of it.
    let wall_y = distance + rng.range(0.0, 0.3);
    objects.push(wall(&mut rng, wall_y, outdoor));
    objects.push(floor(&mut rng));

    let gauge_x = rng.range(-0.3, 0.3);
    let spec = match &request.gauge {
        GaugeChoice::Spec(s) => Some((**s).clone()),
        GaugeChoice::Random(families) => {
            let families = if families.is_empty() {
                DesignFamily::ALL.to_vec()
            } else {
                families.clone()
            };
            let family = *rng.pick(&families);
            Some(random_design(family, &mut rng, GENERIC_GAUGE_TYPE))
        }
        GaugeChoice::Nothing => None,
    };
    let mut gauges = Vec::new();
    let mount_front_y;
    match setting {
        // Cabinet: a painted steel box whose door carries the gauges.
        0 => {
            let depth = rng.range(0.3, 0.6);
            let front = wall_y - depth;
            mount_front_y = front;
            let color = *rng.pick(&[
                [0.55, 0.56, 0.55],
                [0.62, 0.6, 0.52],
                [0.35, 0.42, 0.5],
                [0.7, 0.7, 0.68],
                [0.2, 0.3, 0.22],
            ]);
            let half_w = rng.range(0.4, 0.9);
            let center_x = gauge_x + rng.range(-0.25, 0.25);
            objects.push(SceneObject {
                shape: Shape::Cuboid {
                    center: Point3::new(center_x, front + depth / 2.0, 1.0),
                    axes: Rotation3::identity(),
                    half: Vector3::new(half_w, depth / 2.0, 1.0),
                },
                material: Material {
                    pattern: Pattern::PaintedMetal { panel_m: half_w },
                    accent: color.map(|c| c * 0.4),
                    specular: 0.15,
                    shininess: 25.0,
                    seed: rng.next_u64(),
                    ..Material::matte(color)
                },
                casts_shadow: true,
                occludes_gauge: None,
            });
        }
        // Pipe rack: pipes in front of the wall; the gauge stands on one.
        1 => {
            let pipe_y = wall_y - rng.range(0.15, 0.35);
            mount_front_y = pipe_y - 0.06;
            let r = rng.range(0.03, 0.08);
            let pipe_z = height - rng.range(0.12, 0.25);
            objects.push(pipe(
                &mut rng,
                [-4.0, pipe_y, pipe_z],
                [4.0, pipe_y, 0.0],
                r,
            ));
        }
        // Plain wall with a mounting plate.
        _ => {
            let plate = rng.range(0.15, 0.3);
            objects.push(SceneObject {
                shape: Shape::Rect {
                    center: Point3::new(gauge_x, wall_y - 0.005, height),
                    u: Vector3::x(),
                    v: -Vector3::z(),
                    half_u: plate,
                    half_v: plate * rng.range(0.8, 1.2),
                },
                material: Material {
                    specular: 0.1,
                    ..Material::matte(*rng.pick(&[
                        [0.6, 0.6, 0.6],
                        [0.3, 0.3, 0.32],
                        [0.7, 0.68, 0.6],
                    ]))
                },
                casts_shadow: true,
                occludes_gauge: None,
            });
            mount_front_y = wall_y - 0.005;
        }
    }
    let mut target = None;
    if let Some(spec) = spec {
        let value = request
            .value
            .unwrap_or_else(|| spec.scale.min + rng.unit() * (spec.scale.max - spec.scale.min));
        let yaw = request.yaw_deg.unwrap_or_else(|| match request.view {
            View::Zoomed => rng.range(-12.0, 12.0),
            _ => rng.range(-25.0, 25.0),
        });
        let body_mm = 40.0;
        let pivot_y = mount_front_y - (body_mm * 0.001);
        gauges.push(PlacedGauge {
            value,
            pivot_in_world: [gauge_x, pivot_y, height],
            yaw_deg: yaw,
            tilt_deg: rng.range(-6.0, 6.0),
            roll_deg: rng.range(-3.0, 3.0),
            glass_haze: if rng.chance(0.3) {
                rng.range(0.05, 0.5)
            } else {
                rng.range(0.0, 0.05)
            },
            has_glass: rng.chance(0.92),
            spec,
        });
        if setting == 1 {
            // The stem from the pipe to the gauge.
            objects.push(pipe(
                &mut rng,
                [gauge_x, pivot_y + 0.03, height - 0.03],
                [gauge_x, pivot_y + 0.03, height - 0.22],
                0.008,
            ));
        }
        target = Some(0);
    }
    let extra_families: &[DesignFamily] = if request.extra_families.is_empty() {
        &DesignFamily::ALL
    } else {
        &request.extra_families
    };
    for k in 0..request.extra_gauges {
        let family = *rng.pick(extra_families);
        let spec = random_design(family, &mut rng, GENERIC_GAUGE_TYPE);
        let side = if k % 2 == 0 { 1.0 } else { -1.0 };
        let dx = side * rng.range(0.3, 0.7) * (1 + k / 2) as f64;
        let value = spec.scale.max * rng.unit();
        gauges.push(PlacedGauge {
            value,
            pivot_in_world: [
                gauge_x + dx,
                mount_front_y - 0.04,
                height + rng.range(-0.2, 0.2),
            ],
            yaw_deg: rng.range(-10.0, 10.0),
            tilt_deg: 0.0,
            roll_deg: rng.range(-2.0, 2.0),
            glass_haze: rng.range(0.0, 0.2),
            has_glass: true,
            spec,
        });
    }
    add_clutter(
        &mut rng,
        &mut objects,
        gauge_x,
        height,
        mount_front_y,
        &gauges,
    );
    if request.round_decoys > 0 {
        let mut decoy_rng = Rng::derive(seed, 0xdec0);
        for _ in 0..request.round_decoys {
            let at = wall_spot(&mut decoy_rng, gauge_x, height, mount_front_y);
            if decoy_rng.chance(0.3) {
                indicator_lamp(&mut decoy_rng, &mut objects, at, &gauges);
            } else {
                round_thing(&mut decoy_rng, &mut objects, at, &gauges);
            }
        }
    }
    let occlusion = request.occlusion.unwrap_or_else(|| {
        *rng.pick(&[
            Occlusion::None,
            Occlusion::None,
            Occlusion::Slight,
            Occlusion::Serious,
        ])
    });
    if let (Some(g), true) = (target, occlusion != Occlusion::None) {
        objects.push(occluder(&mut rng, &gauges[g], occlusion, g));
    }

    // The robot parks in front of the gauge with navigation error.
    let cam_h = rng.range(CAMERA_HEIGHT_RANGE_M.0, CAMERA_HEIGHT_RANGE_M.1);
    let mount = PtzMount {
        position_in_world: Point3::new(gauge_x + rng.normal() * 0.08, rng.normal() * 0.08, cam_h),
        heading_rad: (rng.normal() * 2.5).to_radians(),
    };
    let lens = ZoomLens {
        principal_offset_px: [rng.normal() * 2.0, rng.normal() * 2.0],
        ..ZoomLens::default()
    };
    let [w, h] = request.size_px;
    let aim_at = target
        .map(|g| Point3::from(gauges[g].pivot_in_world))
        .unwrap_or(Point3::new(gauge_x, wall_y, height));
    let (pose, zoom) = match request.view {
        View::Manual {
            pan_deg,
            tilt_deg,
            zoom,
        } => (
            PanTilt {
                pan_rad: pan_deg.to_radians(),
                tilt_rad: tilt_deg.to_radians(),
            },
            zoom,
        ),
        View::Wide => {
            let ideal = mount.pan_tilt_toward(aim_at);
            let zoom = (rng.range(0.0, 6f64.ln())).exp();
            let cam = lens.camera(zoom, w, h);
            // Aiming from the map leaves the gauge anywhere in the frame, sometimes at its edge.
            let half_fov_x = (w as f64 / 2.0 / cam.focal_length_px).atan();
            let half_fov_y = (h as f64 / 2.0 / cam.focal_length_px).atan();
            (
                PanTilt {
                    pan_rad: ideal.pan_rad + rng.range(-0.85, 0.85) * half_fov_x,
                    tilt_rad: ideal.tilt_rad + rng.range(-0.8, 0.8) * half_fov_y,
                },
                zoom,
            )
        }
        View::Zoomed => {
            let ideal = mount.pan_tilt_toward(aim_at);
            let dist = (aim_at - mount.position_in_world).norm();
            let extent_m = target
                .map(|g| gauges[g].spec.housing_extent_mm() * 0.001)
                .unwrap_or(0.12);
            let fill = rng.range(0.62, 0.85);
            let focal_px_wanted = fill * h as f64 * dist / extent_m;
            let f1 = lens.camera(1.0, w, h).focal_length_px;
            let zoom = (focal_px_wanted / f1).clamp(1.0, lens.max_zoom());
            let cam = lens.camera(zoom, w, h);
            // Residual misalignment left by camera alignment: a few per cent of the frame.
            let off_x = rng.normal() * 0.035 * w as f64;
            let off_y = rng.normal() * 0.035 * h as f64;
            (
                PanTilt {
                    pan_rad: ideal.pan_rad - (off_x / cam.focal_length_px).atan(),
                    tilt_rad: ideal.tilt_rad + (off_y / cam.focal_length_px).atan(),
                },
                zoom,
            )
        }
    };
    let effects = random_effects(&mut rng, &lighting, request.view, zoom);
    Generated {
        scene: Scene {
            objects,
            gauges,
            lighting,
        },
        rig: CameraRig {
            lens,
            mount,
            pose,
            zoom,
            width_px: w,
            height_px: h,
            effects,
        },
        target,
    }
}

fn wall(rng: &mut Rng, wall_y: f64, outdoor: bool) -> SceneObject {
    let base = if outdoor {
        *rng.pick(&[
            [0.45, 0.44, 0.42],
            [0.55, 0.52, 0.46],
            [0.35, 0.35, 0.36],
            [0.5, 0.45, 0.38],
        ])
    } else {
        *rng.pick(&[
            [0.75, 0.75, 0.72],
            [0.62, 0.64, 0.6],
            [0.7, 0.66, 0.58],
            [0.5, 0.55, 0.6],
        ])
    };
    let pattern = match rng.below(3) {
        0 => Pattern::Concrete {
            scale_m: rng.range(0.2, 1.0),
            contrast: rng.range(0.08, 0.25),
        },
        1 => Pattern::Tiles {
            size_m: *rng.pick(&[0.15, 0.2, 0.3, 0.6]),
        },
        _ => Pattern::PaintedMetal {
            panel_m: rng.range(0.5, 1.2),
        },
    };
    SceneObject {
        shape: Shape::Plane {
            origin: Point3::new(0.0, wall_y, 0.0),
            u: Vector3::x(),
            v: -Vector3::z(),
        },
        material: Material {
            accent: base.map(|c| c * 0.55),
            pattern,
            seed: rng.next_u64(),
            ..Material::matte(base)
        },
        casts_shadow: false,
        occludes_gauge: None,
    }
}

fn floor(rng: &mut Rng) -> SceneObject {
    let base = *rng.pick(&[[0.3, 0.3, 0.3], [0.4, 0.38, 0.34], [0.25, 0.35, 0.3]]);
    SceneObject {
        shape: Shape::Plane {
            origin: Point3::origin(),
            u: Vector3::x(),
            v: Vector3::y(),
        },
        material: Material {
            pattern: Pattern::Concrete {
                scale_m: 0.5,
                contrast: 0.2,
            },
            seed: rng.next_u64(),
            ..Material::matte(base)
        },
        casts_shadow: false,
        occludes_gauge: None,
    }
}

fn pipe(rng: &mut Rng, a: [f64; 3], b_or_dir: [f64; 3], radius: f64) -> SceneObject {
    // `b_or_dir` with a zero z means "horizontal along x from a[0] to b[0]".
    let b = if b_or_dir[2] == 0.0 {
        [b_or_dir[0], a[1], a[2]]
    } else {
        b_or_dir
    };
    let color = *rng.pick(&[
        [0.6, 0.6, 0.62],
        [0.55, 0.12, 0.1],
        [0.15, 0.3, 0.6],
        [0.7, 0.6, 0.1],
        [0.2, 0.45, 0.25],
        [0.4, 0.4, 0.4],
    ]);
    SceneObject {
        shape: Shape::Tube {
            a: a.into(),
            b: b.into(),
            radius,
        },
        material: Material {
            specular: rng.range(0.1, 0.5),
            shininess: rng.range(15.0, 80.0),
            ..Material::matte(color)
        },
        casts_shadow: true,
        occludes_gauge: None,
    }
}

/// Pipes, cable trays, labels, switches, lamps and round things that are not gauges.
fn add_clutter(
    rng: &mut Rng,
    objects: &mut Vec<SceneObject>,
    gx: f64,
    gz: f64,
    front_y: f64,
    gauges: &[PlacedGauge],
) {
    let count = rng.below(14) + 4;
    for _ in 0..count {
        let [x, y, z] = wall_spot(rng, gx, gz, front_y);
        match rng.below(7) {
            0 => {
                // Pipe across the view, horizontal or vertical.
                let r = rng.range(0.015, 0.07);
                let py = front_y - rng.range(0.05, 0.4);
                let clear = gauges.iter().all(|g| {
                    (g.pivot_in_world[2] - z).abs() > r + g.spec.housing_extent_mm() * 0.0005 + 0.03
                });
                if rng.chance(0.5) && clear {
                    objects.push(pipe(rng, [gx - 4.0, py, z], [gx + 4.0, 0.0, 0.0], r));
                } else if gauges.iter().all(|g| {
                    (g.pivot_in_world[0] - x).abs() > r + g.spec.housing_extent_mm() * 0.0005 + 0.03
                }) {
                    objects.push(pipe(rng, [x, py, 0.0], [x, py, 3.0], r));
                }
            }
            1 => {
                // Label plate.
                let (hu, hv) = (rng.range(0.03, 0.12), rng.range(0.012, 0.04));
                if clear_of_gauges(gauges, x, z, hu.max(hv)) {
                    let plate = *rng.pick(&[
                        [0.85, 0.85, 0.8],
                        [0.9, 0.8, 0.2],
                        [0.2, 0.35, 0.7],
                        [0.8, 0.8, 0.82],
                    ]);
                    objects.push(SceneObject {
                        shape: Shape::Rect {
                            center: Point3::new(x, y, z),
                            u: Vector3::x(),
                            v: -Vector3::z(),
                            half_u: hu,
                            half_v: hv,
                        },
                        material: Material {
                            accent: [0.05, 0.05, 0.05],
                            pattern: Pattern::Label {
                                line_m: hv * rng.range(0.4, 0.9),
                            },
                            seed: rng.next_u64(),
                            specular: 0.2,
                            shininess: 30.0,
                            ..Material::matte(plate)
                        },
                        casts_shadow: false,
                        occludes_gauge: None,
                    });
                }
            }
            2 => {
                // Switch or breaker: a small box.
                let half = Vector3::new(
                    rng.range(0.015, 0.05),
                    rng.range(0.01, 0.04),
                    rng.range(0.02, 0.06),
                );
                if clear_of_gauges(gauges, x, z, half.x.max(half.z)) {
                    let color = *rng.pick(&[
                        [0.1, 0.1, 0.1],
                        [0.8, 0.8, 0.78],
                        [0.6, 0.1, 0.1],
                        [0.1, 0.2, 0.5],
                    ]);
                    objects.push(SceneObject {
                        shape: Shape::Cuboid {
                            center: Point3::new(x, front_y - half.y, z),
                            axes: Rotation3::identity(),
                            half,
                        },
                        material: Material {
                            specular: 0.3,
                            shininess: 40.0,
                            ..Material::matte(color)
                        },
                        casts_shadow: true,
                        occludes_gauge: None,
                    });
                }
            }
            3 => indicator_lamp(rng, objects, [x, y, z], gauges),
            4 => round_thing(rng, objects, [x, y, z], gauges),
            5 => {
                // Cable tray: a long shallow box high or low.
                let tz = if rng.chance(0.5) {
                    gz + rng.range(0.35, 0.9)
                } else {
                    gz - rng.range(0.35, 0.8)
                };
                let clear = gauges.iter().all(|g| {
                    (g.pivot_in_world[2] - tz).abs()
                        > 0.06 + g.spec.housing_extent_mm() * 0.0005 + 0.02
                });
                if clear {
                    objects.push(SceneObject {
                        shape: Shape::Cuboid {
                            center: Point3::new(gx, front_y - 0.08, tz),
                            axes: Rotation3::identity(),
                            half: Vector3::new(3.0, 0.08, rng.range(0.02, 0.05)),
                        },
                        material: Material {
                            specular: 0.3,
                            shininess: 20.0,
                            pattern: Pattern::Stripes { period_m: 0.05 },
                            accent: [0.35, 0.35, 0.35],
                            ..Material::matte([0.55, 0.55, 0.55])
                        },
                        casts_shadow: true,
                        occludes_gauge: None,
                    });
                }
            }
            _ => {
                // Hazard tape or a warning sign.
                let (hu, hv) = (rng.range(0.05, 0.2), rng.range(0.02, 0.08));
                if clear_of_gauges(gauges, x, z, hu.max(hv)) {
                    objects.push(SceneObject {
                        shape: Shape::Rect {
                            center: Point3::new(x, y, z),
                            u: Vector3::new(1.0, 0.0, 1.0).normalize(),
                            v: Vector3::new(1.0, 0.0, -1.0).normalize(),
                            half_u: hu,
                            half_v: hv,
                        },
                        material: Material {
                            pattern: Pattern::Stripes { period_m: 0.04 },
                            accent: [0.05, 0.05, 0.05],
                            ..Material::matte([0.85, 0.7, 0.05])
                        },
                        casts_shadow: false,
                        occludes_gauge: None,
                    });
                }
            }
        }
    }
}

/// A random place on the wall around the gauge at `(gx, gz)`, just in front of `front_y`.
fn wall_spot(rng: &mut Rng, gx: f64, gz: f64, front_y: f64) -> [f64; 3] {
    let x = gx + rng.range(-1.6, 1.6);
    let z = (gz + rng.range(-0.9, 0.9)).max(0.1);
    let y = front_y - rng.range(0.002, 0.02);
    [x, y, z]
}

/// Whether a round object of radius `r` at `(x, z)` on the wall leaves every gauge clear.
fn clear_of_gauges(gauges: &[PlacedGauge], x: f64, z: f64, r: f64) -> bool {
    gauges.iter().all(|g| {
        let [px, _, pz] = g.pivot_in_world;
        let gr = g.spec.housing_extent_mm() * 0.0005;
        (x - px).hypot(z - pz) > gr + r + 0.02
    })
}

/// Indicator lamp at `[x, y, z]`: a lit or unlit coloured disc in a dark ring.
fn indicator_lamp(
    rng: &mut Rng,
    objects: &mut Vec<SceneObject>,
    [x, y, z]: [f64; 3],
    gauges: &[PlacedGauge],
) {
    let r = rng.range(0.01, 0.03);
    if clear_of_gauges(gauges, x, z, r * 1.5) {
        let color = *rng.pick(&[
            [0.9, 0.1, 0.05],
            [0.1, 0.8, 0.15],
            [0.95, 0.7, 0.05],
            [0.9, 0.9, 0.9],
        ]);
        let lit = rng.chance(0.5);
        objects.push(disc(
            Point3::new(x, y - 0.004, z),
            0.0,
            r,
            color,
            if lit {
                color.map(|c| c * 1.5)
            } else {
                [0.0; 3]
            },
        ));
        objects.push(disc(
            Point3::new(x, y - 0.003, z),
            r,
            r * 1.5,
            [0.08, 0.08, 0.08],
            [0.0; 3],
        ));
    }
}

/// A round thing that is not a gauge at `[x, y, z]`: a vent, sticker, handwheel, a clock's
/// back.
fn round_thing(
    rng: &mut Rng,
    objects: &mut Vec<SceneObject>,
    [x, y, z]: [f64; 3],
    gauges: &[PlacedGauge],
) {
    let r = rng.range(0.03, 0.12);
    if clear_of_gauges(gauges, x, z, r) {
        let color = *rng.pick(&[
            [0.8, 0.8, 0.78],
            [0.6, 0.1, 0.1],
            [0.15, 0.15, 0.15],
            [0.9, 0.75, 0.1],
        ]);
        let hole = if rng.chance(0.5) {
            r * rng.range(0.6, 0.85)
        } else {
            0.0
        };
        let mut o = disc(Point3::new(x, y - 0.01, z), hole, r, color, [0.0; 3]);
        if rng.chance(0.4) {
            o.material.pattern = Pattern::Stripes { period_m: r * 0.2 };
            o.material.accent = color.map(|c| c * 0.3);
        }
        objects.push(o);
        if hole > 0.0 {
            // Spokes of a handwheel.
            objects.push(SceneObject {
                shape: Shape::Rect {
                    center: Point3::new(x, y - 0.012, z),
                    u: Vector3::x(),
                    v: -Vector3::z(),
                    half_u: hole,
                    half_v: r * 0.06,
                },
                material: Material::matte(color),
                casts_shadow: true,
                occludes_gauge: None,
            });
        }
    }
}

fn disc(
    center: Point3<f64>,
    r_inner: f64,
    r_outer: f64,
    albedo: [f64; 3],
    emission: [f64; 3],
) -> SceneObject {
    SceneObject {
        shape: Shape::Annulus {
            center,
            u: Vector3::x(),
            v: -Vector3::z(),
            r_inner,
            r_outer,
            square: false,
        },
        material: Material {
            emission,
            specular: 0.2,
            shininess: 30.0,
            ..Material::matte(albedo)
        },
        casts_shadow: true,
        occludes_gauge: None,
    }
}

/// Area share of a unit-radius disc beyond a chord at distance `d` from the centre.
fn segment_fraction(d: f64) -> f64 {
    let d = d.clamp(-1.0, 1.0);
    (d.acos() - d * (1.0 - d * d).sqrt()) / std::f64::consts::PI
}

/// A flat occluder (leaf, paper, cloth, cable cover) in front of the dial whose straight
/// edge cuts off the wanted share of it, as seen face-on.
fn occluder(rng: &mut Rng, gauge: &PlacedGauge, level: Occlusion, g: usize) -> SceneObject {
    let (lo, hi) = level.hidden_range();
    let want = rng.range(lo, hi);
    // Solve segment_fraction(d) = want by bisection (it falls monotonically in d).
    let (mut a, mut b) = (-1.0, 1.0);
    for _ in 0..50 {
        let m = (a + b) / 2.0;
        if segment_fraction(m) > want {
            a = m
        } else {
            b = m
        }
    }
    let d = (a + b) / 2.0;
    let f = gauge.frame();
    let r_m = gauge.spec.dial_diameter_mm * 0.0005;
    let big = gauge.spec.housing_extent_mm() * 0.001 * 1.5;
    let phi = rng.range(0.0, std::f64::consts::TAU);
    let dir = f.u * phi.cos() + f.v * phi.sin();
    let along = dir.cross(&f.n);
    let lift_m = gauge.spec.housing.depth_mm * 0.001 + rng.range(0.005, 0.03);
    let center = f.pivot + f.n * lift_m + dir * (d * r_m + big);
    let color = *rng.pick(&[
        [0.25, 0.45, 0.15],
        [0.5, 0.4, 0.25],
        [0.8, 0.8, 0.75],
        [0.1, 0.1, 0.1],
        [0.6, 0.55, 0.2],
    ]);
    SceneObject {
        shape: Shape::Rect {
            center,
            u: dir,
            v: along,
            half_u: big,
            half_v: big,
        },
        material: Material {
            pattern: Pattern::Concrete {
                scale_m: 0.02,
                contrast: 0.3,
            },
            seed: rng.next_u64(),
            ..Material::matte(color)
        },
        casts_shadow: true,
        occludes_gauge: Some(g),
    }
}

/// Camera effects for a frame: auto exposure and white balance that miss a little, noise
/// that grows in dim light, focus and vibration blur, compression.
fn random_effects(rng: &mut Rng, lighting: &Lighting, view: View, zoom: f64) -> SensorEffects {
    let dim = lighting.scene == LightingScene::Indoor;
    let estimated_k = lighting.key_temperature_k + rng.normal() * 400.0;
    let light = rgb_from_temperature(estimated_k);
    let white_balance = [1.0 / light[0], 1.0, 1.0 / light[2]];
    let defocus = match view {
        View::Zoomed => rng.range(0.0, 1.2) * (zoom / 20.0).sqrt().max(0.4),
        _ => rng.range(0.0, 0.8),
    };
    let shake = if rng.chance(0.3) {
        rng.range(0.3, 2.5)
    } else {
        0.0
    };
    SensorEffects {
        defocus_radius_px: defocus,
        motion_blur_px: shake,
        motion_blur_dir_rad: rng.range(0.0, std::f64::consts::PI),
        vignetting: rng.range(0.05, 0.35),
        exposure_ev: rng.normal() * 0.3 + if dim { 0.3 } else { -0.1 },
        read_noise_e: if dim {
            rng.range(4.0, 12.0)
        } else {
            rng.range(2.0, 5.0)
        },
        full_well_e: if dim {
            rng.range(1500.0, 4000.0)
        } else {
            rng.range(4000.0, 9000.0)
        },
        white_balance,
        jpeg_quality: Some(rng.range(60.0, 95.0) as u8),
        ..SensorEffects::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_fraction_spans_the_disc() {
        assert!((segment_fraction(0.0) - 0.5).abs() < 1e-12);
        assert!(segment_fraction(1.0).abs() < 1e-12);
        assert!((segment_fraction(-1.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn round_decoys_add_objects_and_change_nothing_else() {
        let plain = SceneRequest::default();
        let with = SceneRequest {
            round_decoys: 6,
            ..SceneRequest::default()
        };
        let mut added = 0;
        for seed in 0..8 {
            let (a, b) = (generate(seed, &plain), generate(seed, &with));
            // The decoys come from a stream of their own: the rest of the scene is the same.
            assert_eq!(a.scene.gauges, b.scene.gauges);
            assert_eq!(a.rig, b.rig);
            assert_eq!(
                a.scene.objects[..],
                b.scene.objects[..a.scene.objects.len()]
            );
            added += b.scene.objects.len() - a.scene.objects.len();
        }
        // Each decoy is one to three objects unless it would cover a gauge.
        assert!(added >= 8 * 3, "only {added} objects added over 8 scenes");
    }

    #[test]
    fn the_same_seed_gives_the_same_scene() {
        let req = SceneRequest::default();
        assert_eq!(generate(9, &req), generate(9, &req));
        assert_ne!(generate(9, &req).scene, generate(10, &req).scene);
    }

    #[test]
    fn extra_gauges_come_from_the_requested_families_only() {
        let family_of = |g: &PlacedGauge| g.spec.description.clone();
        let mut extras = 0;
        let mut all_families = std::collections::BTreeSet::new();
        for seed in 0..30 {
            let mut req = SceneRequest {
                gauge: GaugeChoice::Random(vec![DesignFamily::Pressure]),
                extra_gauges: 2,
                extra_families: vec![DesignFamily::DarkFace, DesignFamily::Pressure],
                ..SceneRequest::default()
            };
            for g in &generate(seed, &req).scene.gauges {
                let d = family_of(g);
                assert!(
                    d == "random dark-face design" || d == "random pressure design",
                    "seed {seed}: {d}"
                );
                extras += 1;
            }
            req.extra_families.clear();
            for g in &generate(seed, &req).scene.gauges {
                all_families.insert(family_of(g));
            }
        }
        assert_eq!(extras, 90);
        // Without a list the extras come from every family, so the restriction above is
        // what kept the others out.
        assert!(all_families.len() > 3, "{all_families:?}");
    }
}
