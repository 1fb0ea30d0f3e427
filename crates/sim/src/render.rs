//! The renderer: a ray caster that traces every pixel's rays through the PTZ camera's lens
//! model into the scene, shades them with the scene's light (shadows, pointer parallax,
//! glass reflection and glare), then hands the optical image to the sensor model.
//!
//! Pixels are traced independently with noise keyed on `(seed, x, y)`, so the output is
//! byte-identical whatever the number of threads.

use std::sync::Arc;

use gaugebot_gauge::face::{render_dial, render_pointer};
use gaugebot_gauge::spec::HousingShape;
use gaugebot_geometry::{PanTilt, PinholeCamera, PtzMount, ZoomLens};
use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::lighting::Lighting;
use crate::noise::fbm;
use crate::radiance::{RadianceImage, linear_from_srgb};
use crate::rng::mix64;
use crate::scene::{Material, Pattern, PlacedGauge, Scene};
use crate::sensor::SensorEffects;
use crate::shape::{Ray, Shape, SurfaceHit};
use crate::texture::Texture;

/// The camera: lens, where the pan-tilt head stands, its pose, zoom and output size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRig {
    /// Zoom lens and sensor.
    pub lens: ZoomLens,
    /// Pan-tilt head position and heading.
    pub mount: PtzMount,
    /// Head pose.
    pub pose: PanTilt,
    /// Optical zoom factor, 1 (wide) .. `lens.max_zoom()`.
    pub zoom: f64,
    /// Output image width, pixels.
    pub width_px: u32,
    /// Output image height, pixels.
    pub height_px: u32,
    /// Sensor and image-processing effects.
    pub effects: SensorEffects,
}

impl CameraRig {
    /// The pinhole model at the current zoom.
    pub fn camera(&self) -> PinholeCamera {
        self.lens.camera(self.zoom, self.width_px, self.height_px)
    }

    /// Camera pose in the world.
    pub fn world_from_camera(&self) -> Isometry3<f64> {
        self.mount.world_from_camera(self.pose)
    }
}

/// Quality settings of the renderer.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RenderOptions {
    /// Rays per pixel along each axis (2 gives 4 stratified rays per pixel).
    pub samples_per_axis: u32,
    /// Side of the dial and pointer textures, pixels.
    pub texture_size_px: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            samples_per_axis: 2,
            texture_size_px: 1024,
        }
    }
}

/// What a primitive is, for shading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Role {
    /// Clutter object, index into the scene's objects.
    Object(usize),
    /// A gauge's printed dial.
    Dial(usize),
    /// A gauge's pointer layer (transparent except the pointer).
    Pointer(usize),
    /// A gauge's cover glass.
    Glass(usize),
    /// A gauge's bezel, housing or body.
    Housing(usize),
}

impl Role {
    /// The gauge this primitive belongs to, if any.
    pub(crate) fn gauge(self) -> Option<usize> {
        match self {
            Role::Object(_) => None,
            Role::Dial(g) | Role::Pointer(g) | Role::Glass(g) | Role::Housing(g) => Some(g),
        }
    }
}

#[derive(Debug, Clone)]
pub(crate) struct Primitive {
    pub(crate) shape: Shape,
    pub(crate) role: Role,
    casts_shadow: bool,
}

/// Per-gauge data the shader needs.
struct GaugeLook {
    dial: Arc<Texture>,
    pointer: Arc<Texture>,
    texels_per_m: f64,
    texture_half_px: f64,
    housing: Material,
    pointer_color: [f64; 3],
    haze: f64,
    haze_seed: u64,
}

/// A scene turned into primitives and textures, ready to trace.
pub struct PreparedScene {
    pub(crate) prims: Vec<Primitive>,
    looks: Vec<GaugeLook>,
    materials: Vec<Material>,
    lighting: Lighting,
}

/// Millimetres to metres.
const M_PER_MM: f64 = 1e-3;
/// Ray offset that keeps a secondary ray from meeting the surface it leaves, metres.
const RAY_EPSILON_M: f64 = 1e-5;

/// The least height of the pointer's layer above the dial, millimetres: ten ray epsilons,
/// far below what a camera can see.
const MIN_POINTER_LIFT_MM: f64 = 0.1;
/// Depth of a gauge's body behind the dial, millimetres.
const BODY_DEPTH_MM: f64 = 40.0;

impl PreparedScene {
    /// Draws gauge textures and builds the primitive list.
    pub fn new(scene: &Scene, options: &RenderOptions) -> Result<PreparedScene, SimError> {
        let mut prims: Vec<Primitive> = scene
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| Primitive {
                shape: o.shape.clone(),
                role: Role::Object(i),
                casts_shadow: o.casts_shadow,
            })
            .collect();
        let mut looks = Vec::with_capacity(scene.gauges.len());
        for (g, gauge) in scene.gauges.iter().enumerate() {
            prims.extend(gauge_primitives(g, gauge));
            looks.push(gauge_look(g, gauge, options)?);
        }
        Ok(PreparedScene {
            prims,
            looks,
            materials: scene.objects.iter().map(|o| o.material).collect(),
            lighting: scene.lighting.clone(),
        })
    }

    /// The nearest primitive hit in `(t_min, t_max)`.
    pub(crate) fn nearest(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<(usize, SurfaceHit)> {
        let mut best: Option<(usize, SurfaceHit)> = None;
        let mut limit = t_max;
        for (i, p) in self.prims.iter().enumerate() {
            if let Some(hit) = p.shape.intersect(ray, t_min, limit) {
                limit = hit.t;
                best = Some((i, hit));
            }
        }
        best
    }

    /// Alpha of a gauge's pointer layer at surface coordinates (metres).
    fn pointer_alpha(&self, g: usize, uv: [f64; 2], footprint_m: f64) -> [f32; 4] {
        let look = &self.looks[g];
        let (tu, tv) = look.texel(uv);
        look.pointer.sample(tu, tv, footprint_m * look.texels_per_m)
    }

    /// Fraction of the key light reaching `point` along `dir` (1 = fully lit).
    fn light_transmission(&self, point: Point3<f64>, dir: Vector3<f64>) -> f64 {
        let ray = Ray { origin: point, dir };
        let mut transmission = 1.0;
        for p in &self.prims {
            if !p.casts_shadow {
                continue;
            }
            let Some(hit) = p.shape.intersect(&ray, RAY_EPSILON_M, f64::INFINITY) else {
                continue;
            };
            match p.role {
                Role::Pointer(g) => {
                    let a = self.pointer_alpha(g, hit.uv, 1e-4)[3] as f64;
                    transmission *= 1.0 - a;
                }
                _ => return 0.0,
            }
            if transmission <= 1e-3 {
                return 0.0;
            }
        }
        transmission
    }

    /// Radiance seen along `ray` (linear RGB). `jitter` in `[0,1)^2` places the soft-shadow
    /// sample on the key light's disc; `pixel_angle` is the angle one sample spans.
    fn trace(&self, ray: &Ray, jitter: [f64; 2], pixel_angle: f64, depth: u32) -> [f64; 3] {
        let Some((i, hit)) = self.nearest(ray, RAY_EPSILON_M, f64::INFINITY) else {
            // A ray leaving the scene (above the horizon) sees the sky or ceiling.
            return self.reflection(ray.dir);
        };
        let point = ray.origin + ray.dir * hit.t;
        let footprint_m = hit.t * pixel_angle / hit.normal.dot(&ray.dir).abs().max(0.05);
        let behind = |me: &Self| {
            if depth >= 5 {
                return [0.0; 3];
            }
            let next = Ray {
                origin: point + ray.dir * RAY_EPSILON_M,
                dir: ray.dir,
            };
            me.trace(&next, jitter, pixel_angle, depth + 1)
        };
        let prim = &self.prims[i];
        match prim.role {
            Role::Object(o) => {
                let m = &self.materials[o];
                let albedo = pattern_albedo(m, hit.uv, footprint_m);
                let lit = self.shade(
                    point,
                    hit.normal,
                    ray.dir,
                    albedo,
                    m.specular,
                    m.shininess,
                    jitter,
                );
                add(lit, m.emission)
            }
            Role::Housing(g) => {
                let m = self.looks[g].housing;
                let lit = self.shade(
                    point,
                    hit.normal,
                    ray.dir,
                    m.albedo,
                    m.specular,
                    m.shininess,
                    jitter,
                );
                add(lit, m.emission)
            }
            Role::Dial(g) => {
                let look = &self.looks[g];
                let (tu, tv) = look.texel(hit.uv);
                let s = look.dial.sample(tu, tv, footprint_m * look.texels_per_m);
                if s[3] < 1e-3 {
                    return behind(self);
                }
                let albedo = [s[0] as f64, s[1] as f64, s[2] as f64].map(|c| c / s[3] as f64);
                let lit = self.shade(point, hit.normal, ray.dir, albedo, 0.04, 20.0, jitter);
                if s[3] >= 0.999 {
                    lit
                } else {
                    mix(behind(self), lit, s[3] as f64)
                }
            }
            Role::Pointer(g) => {
                let s = self.pointer_alpha(g, hit.uv, footprint_m);
                let a = s[3] as f64;
                if a < 1e-3 {
                    return behind(self);
                }
                let albedo = [s[0] as f64, s[1] as f64, s[2] as f64].map(|c| c / a);
                let albedo = if albedo.iter().all(|c| c.is_finite()) {
                    albedo
                } else {
                    self.looks[g].pointer_color
                };
                let lit = self.shade(point, hit.normal, ray.dir, albedo, 0.25, 40.0, jitter);
                if a >= 0.999 {
                    lit
                } else {
                    mix(behind(self), lit, a)
                }
            }
            Role::Glass(g) => {
                let look = &self.looks[g];
                let cos_i = hit.normal.dot(&ray.dir).abs();
                // Schlick's Fresnel term for glass (n = 1.5, R0 = 0.04).
                let fresnel = 0.04 + 0.96 * (1.0 - cos_i).powi(5);
                let reflected = ray.dir - hit.normal * 2.0 * ray.dir.dot(&hit.normal);
                let env = self.reflection(reflected);
                let through = behind(self);
                let smudge = fbm(hit.uv[0] * 80.0, hit.uv[1] * 80.0, 4, look.haze_seed);
                let haze = look.haze * (0.4 + 0.6 * smudge);
                let scatter = add(
                    self.lighting.fill_rgb,
                    self.lighting.key_rgb.map(|k| k * 0.3),
                );
                let mut out = [0.0; 3];
                for c in 0..3 {
                    out[c] = (1.0 - fresnel) * (1.0 - 0.5 * haze) * through[c] * 0.97
                        + fresnel * env[c]
                        + 0.5 * haze * scatter[c] * 0.6;
                }
                out
            }
        }
    }

    /// Diffuse plus specular shading of a surface point.
    #[allow(clippy::too_many_arguments)]
    fn shade(
        &self,
        point: Point3<f64>,
        normal: Vector3<f64>,
        view_dir: Vector3<f64>,
        albedo: [f64; 3],
        specular: f64,
        shininess: f64,
        jitter: [f64; 2],
    ) -> [f64; 3] {
        let light = &self.lighting;
        let l = jittered_direction(light.key_dir(), light.key_radius_rad, jitter);
        let n_dot_l = normal.dot(&l);
        let mut direct = 0.0;
        let mut highlight = 0.0;
        if n_dot_l > 0.0 {
            let lit = self.light_transmission(point + normal * RAY_EPSILON_M, l);
            direct = n_dot_l * lit;
            if specular > 0.0 && lit > 0.0 {
                let h = (l - view_dir).normalize();
                highlight = specular * normal.dot(&h).max(0.0).powf(shininess) * lit;
            }
        }
        // Fill light is hemispherical: surfaces facing down see less of it.
        let fill = 0.75 + 0.25 * normal.z;
        std::array::from_fn(|c| {
            albedo[c] * (light.fill_rgb[c] * fill + light.key_rgb[c] * direct)
                + light.key_rgb[c] * highlight
        })
    }

    /// Environment seen in a mirror direction (glass): sky or ceiling, ground, and the key
    /// light's own image, which is the glare.
    fn reflection(&self, dir: Vector3<f64>) -> [f64; 3] {
        let light = &self.lighting;
        let up = (dir.z * 3.0).clamp(-1.0, 1.0) * 0.5 + 0.5;
        let base: [f64; 3] =
            std::array::from_fn(|c| light.ground_rgb[c] * (1.0 - up) + light.sky_rgb[c] * up);
        let angle = dir
            .normalize()
            .dot(&light.key_dir())
            .clamp(-1.0, 1.0)
            .acos();
        let core = (-(angle / light.key_radius_rad.max(1e-3)).powi(2)).exp();
        // A wide halo from the glass's imperfections, a few degrees across.
        let halo = 0.03 * (-(angle / 0.08).powi(2)).exp();
        std::array::from_fn(|c| base[c] + light.key_rgb[c] * light.glare_gain * (core + halo))
    }
}

impl GaugeLook {
    /// Texel coordinates of gauge surface coordinates (metres from the pivot).
    fn texel(&self, uv: [f64; 2]) -> (f64, f64) {
        (
            self.texture_half_px + uv[0] * self.texels_per_m,
            self.texture_half_px + uv[1] * self.texels_per_m,
        )
    }
}

fn gauge_look(
    g: usize,
    gauge: &PlacedGauge,
    options: &RenderOptions,
) -> Result<GaugeLook, SimError> {
    let spec = &gauge.spec;
    let size = options.texture_size_px;
    let dial = render_dial(spec, size)?;
    let pointer = render_pointer(spec, gauge.value, size)?;
    let frame = spec.face_frame(size);
    let hc = spec
        .housing
        .color
        .0
        .map(|c| linear_from_srgb(c as f32 / 255.0) as f64);
    let pc = spec
        .pointer
        .color
        .0
        .map(|c| linear_from_srgb(c as f32 / 255.0) as f64);
    Ok(GaugeLook {
        dial: Arc::new(Texture::from_rgba(&dial)),
        pointer: Arc::new(Texture::from_rgba(&pointer)),
        texels_per_m: frame.px_per_mm / M_PER_MM,
        texture_half_px: size as f64 / 2.0,
        housing: Material {
            specular: 0.35,
            shininess: 60.0,
            ..Material::matte(hc)
        },
        pointer_color: pc,
        haze: gauge.glass_haze,
        haze_seed: mix64(g as u64 ^ 0x5eed),
    })
}

/// The 3-D parts of a gauge: dial, pointer layer, glass, bezel, inner wall, body.
fn gauge_primitives(g: usize, gauge: &PlacedGauge) -> Vec<Primitive> {
    let spec = &gauge.spec;
    let f = gauge.frame();
    let r_dial = spec.dial_diameter_mm / 2.0 * M_PER_MM;
    let r_out = spec.housing_extent_mm() / 2.0 * M_PER_MM;
    // The pointer's layer keeps clear of the dial by several ray epsilons: at a lift of
    // (nearly) zero the two planes coincide, the dial hides the pointer or a ray continuing
    // past the pointer's clear parts skips the dial, and the dial goes dark.
    let lift_mm = spec.pointer.lift_mm.max(MIN_POINTER_LIFT_MM);
    let depth = spec.housing.depth_mm.max(lift_mm + 1.0);
    let glass_mm = (depth * 0.8).max(lift_mm + 0.8);
    let square = spec.housing.shape == HousingShape::Square;
    let at = |z_mm: f64| f.world_from_face_mm(0.0, 0.0, z_mm);
    let disc = |z_mm: f64, r_inner: f64, r_outer: f64, square: bool| Shape::Annulus {
        center: at(z_mm),
        u: f.u,
        v: f.v,
        r_inner,
        r_outer,
        square,
    };
    let prim = |shape, role, casts_shadow| Primitive {
        shape,
        role,
        casts_shadow,
    };
    let mut parts = vec![
        prim(disc(0.0, 0.0, r_dial, false), Role::Dial(g), true),
        prim(disc(lift_mm, 0.0, r_dial, false), Role::Pointer(g), true),
        prim(disc(depth, r_dial, r_out, square), Role::Housing(g), true),
        prim(
            Shape::Tube {
                a: at(-0.5),
                b: at(depth),
                radius: r_dial,
            },
            Role::Housing(g),
            true,
        ),
    ];
    if gauge.has_glass {
        parts.push(prim(
            disc(glass_mm, 0.0, r_dial, false),
            Role::Glass(g),
            false,
        ));
    }
    if square {
        // A box behind the dial, and the flange's four sides from the dial to its front.
        parts.push(prim(
            Shape::Cuboid {
                center: at(-(BODY_DEPTH_MM + 0.5) / 2.0),
                axes: Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
                    f.u, f.v, f.n,
                ])),
                half: Vector3::new(r_out, r_out, (BODY_DEPTH_MM - 0.5) / 2.0 * M_PER_MM),
            },
            Role::Housing(g),
            true,
        ));
        let half_depth = depth / 2.0 * M_PER_MM;
        for (side, along) in [(f.u, f.v), (-f.u, f.v), (f.v, f.u), (-f.v, f.u)] {
            parts.push(prim(
                Shape::Rect {
                    center: at(depth / 2.0) + side * r_out,
                    u: along,
                    v: f.n,
                    half_u: r_out,
                    half_v: half_depth,
                },
                Role::Housing(g),
                true,
            ));
        }
    } else {
        parts.push(prim(
            Shape::Tube {
                a: at(-BODY_DEPTH_MM),
                b: at(depth),
                radius: r_out,
            },
            Role::Housing(g),
            true,
        ));
    }
    parts
}

/// A direction inside a cone of half-angle `radius` about `dir`, placed by `jitter`.
fn jittered_direction(dir: Vector3<f64>, radius: f64, jitter: [f64; 2]) -> Vector3<f64> {
    if radius <= 0.0 {
        return dir;
    }
    let helper = if dir.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = dir.cross(&helper).normalize();
    let e2 = dir.cross(&e1);
    let r = radius * jitter[0].sqrt();
    let phi = std::f64::consts::TAU * jitter[1];
    (dir + e1 * (r * phi.cos()) + e2 * (r * phi.sin())).normalize()
}

/// Albedo of a patterned material at surface coordinates (metres); `footprint_m` fades
/// out detail finer than a pixel.
fn pattern_albedo(m: &Material, uv: [f64; 2], footprint_m: f64) -> [f64; 3] {
    let [u, v] = uv;
    let blend =
        |t: f64| -> [f64; 3] { std::array::from_fn(|c| m.albedo[c] * (1.0 - t) + m.accent[c] * t) };
    // Detail smaller than the footprint averages out to its mean.
    let fade = |feature_m: f64| (feature_m / footprint_m.max(1e-9) / 2.0).clamp(0.0, 1.0);
    match m.pattern {
        Pattern::Plain => m.albedo,
        Pattern::Concrete { scale_m, contrast } => {
            let n = fbm(u / scale_m, v / scale_m, 5, m.seed);
            let fine = fbm(u / 0.004, v / 0.004, 2, m.seed ^ 77) - 0.5;
            let k = 1.0 + contrast * (n - 0.5) * 2.0 + 0.15 * contrast * fine * fade(0.004);
            m.albedo.map(|c| (c * k).clamp(0.0, 1.0))
        }
        Pattern::PaintedMetal { panel_m } => {
            let streak = fbm(u / 0.5, v / 0.02, 3, m.seed) - 0.5;
            let seam_d = (u / panel_m - (u / panel_m).round()).abs() * panel_m;
            let seam = if seam_d < 0.0015 {
                0.5 * fade(0.003)
            } else {
                0.0
            };
            let k = 1.0 + 0.08 * streak;
            blend(seam).map(|c| (c * k).clamp(0.0, 1.0))
        }
        Pattern::Tiles { size_m } => {
            let du = (u / size_m - (u / size_m).round()).abs() * size_m;
            let dv = (v / size_m - (v / size_m).round()).abs() * size_m;
            let grout = if du.min(dv) < 0.002 { fade(0.004) } else { 0.0 };
            let tile = fbm((u / size_m).floor(), (v / size_m).floor(), 1, m.seed) - 0.5;
            blend(grout).map(|c| (c * (1.0 + 0.06 * tile)).clamp(0.0, 1.0))
        }
        Pattern::Label { line_m } => {
            let row = (v / line_m).floor();
            let in_row = (v / line_m - row) < 0.55;
            let word = fbm(u / (line_m * 0.8), row * 3.1, 1, m.seed) > 0.45;
            let ink = if in_row && word {
                fade(line_m * 0.5) * 0.9
            } else {
                0.0
            };
            blend(ink)
        }
        Pattern::Stripes { period_m } => {
            let s = ((u / period_m).rem_euclid(1.0) < 0.5) as u8 as f64;
            blend(0.5 + (s - 0.5) * fade(period_m / 2.0))
        }
    }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|c| a[c] + b[c])
}

fn mix(back: [f64; 3], front: [f64; 3], alpha: f64) -> [f64; 3] {
    std::array::from_fn(|c| back[c] * (1.0 - alpha) + front[c] * alpha)
}

/// Traces the optical image (before the sensor) of `scene` through `rig`.
pub fn render_radiance(
    scene: &PreparedScene,
    rig: &CameraRig,
    options: &RenderOptions,
    seed: u64,
) -> RadianceImage {
    let camera = rig.camera();
    let world_from_camera = rig.world_from_camera();
    let origin = Point3::from(world_from_camera.translation.vector);
    let n = options.samples_per_axis.max(1);
    let pixel_angle = 1.0 / camera.focal_length_px / n as f64;
    let width = rig.width_px;
    let rows: Vec<Vec<[f32; 3]>> = (0..rig.height_px)
        .into_par_iter()
        .map(|y| {
            (0..width)
                .map(|x| {
                    let mut sum = [0.0f64; 3];
                    for k in 0..n * n {
                        let h =
                            mix64(seed ^ mix64(((y as u64) << 32 | x as u64) ^ mix64(k as u64)));
                        let r1 = (h & 0xffff) as f64 / 65536.0;
                        let r2 = ((h >> 16) & 0xffff) as f64 / 65536.0;
                        let r3 = ((h >> 32) & 0xffff) as f64 / 65536.0;
                        let r4 = ((h >> 48) & 0xffff) as f64 / 65536.0;
                        let sx = x as f64 + ((k % n) as f64 + r1) / n as f64;
                        let sy = y as f64 + ((k / n) as f64 + r2) / n as f64;
                        let dir = world_from_camera.rotation * camera.ray_from_pixel([sx, sy]);
                        let ray = Ray { origin, dir };
                        let c = scene.trace(&ray, [r3, r4], pixel_angle, 0);
                        for i in 0..3 {
                            sum[i] += c[i];
                        }
                    }
                    let inv = 1.0 / (n * n) as f64;
                    sum.map(|v| (v * inv) as f32)
                })
                .collect()
        })
        .collect();
    RadianceImage {
        width,
        height: rig.height_px,
        pixels: rows.into_iter().flatten().collect(),
    }
}
