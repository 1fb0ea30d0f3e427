//! What a scene is made of: clutter objects with materials, gauges placed in 3-D, and the
//! lighting. A scene is plain data (serialisable), built by [`crate::generate`] from a seed
//! or by hand, and drawn by [`crate::render`].

use gaugebot_gauge::GaugeSpec;
use nalgebra::{Point3, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::lighting::Lighting;
use crate::shape::Shape;

/// A surface pattern, evaluated procedurally from surface coordinates in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Pattern {
    /// Uniform colour.
    Plain,
    /// Blotchy concrete or plaster: multi-scale noise.
    Concrete {
        /// Size of the largest blotches, metres.
        scale_m: f64,
        /// Relative brightness variation.
        contrast: f64,
    },
    /// Painted sheet metal with faint streaks and seams every `panel_m`.
    PaintedMetal {
        /// Panel width between seams, metres.
        panel_m: f64,
    },
    /// Square tiles with dark grout lines.
    Tiles {
        /// Tile side, metres.
        size_m: f64,
    },
    /// Printed label: rows of dark dashes like text on a light plate.
    Label {
        /// Line pitch, metres.
        line_m: f64,
    },
    /// Stripes (hazard tape, cable bundles) along the first surface axis.
    Stripes {
        /// Stripe period, metres.
        period_m: f64,
    },
}

/// How a surface reflects light.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// Diffuse reflectance, linear RGB in `[0, 1]`.
    pub albedo: [f64; 3],
    /// Second colour used by patterns (grout, text, stripes).
    pub accent: [f64; 3],
    /// Pattern.
    pub pattern: Pattern,
    /// Specular reflectance (0 matte .. 1 mirror-like highlight).
    pub specular: f64,
    /// Blinn-Phong exponent of the highlight.
    pub shininess: f64,
    /// Emitted radiance (indicator lamps), linear RGB.
    pub emission: [f64; 3],
    /// Seed of the pattern's noise.
    pub seed: u64,
}

impl Material {
    /// A plain matte material.
    pub fn matte(albedo: [f64; 3]) -> Material {
        Material {
            albedo,
            accent: albedo,
            pattern: Pattern::Plain,
            specular: 0.0,
            shininess: 10.0,
            emission: [0.0; 3],
            seed: 0,
        }
    }
}

/// One piece of clutter (or wall, floor, cabinet, occluder).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Shape.
    #[serde(with = "shape_serde")]
    pub shape: Shape,
    /// Material.
    pub material: Material,
    /// Whether it casts shadows.
    pub casts_shadow: bool,
    /// Set on objects placed to hide part of a gauge (the index of that gauge).
    pub occludes_gauge: Option<usize>,
}

/// A gauge placed in the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlacedGauge {
    /// Its type.
    pub spec: GaugeSpec,
    /// The value it indicates.
    pub value: f64,
    /// Pointer pivot on the dial plane, world frame, metres.
    pub pivot_in_world: [f64; 3],
    /// Rotation about the vertical axis, degrees; 0 faces the robot (dial normal -Y),
    /// positive turns the dial's normal toward +X.
    pub yaw_deg: f64,
    /// Rotation about the dial's horizontal axis, degrees; positive tips the dial to face
    /// upward.
    pub tilt_deg: f64,
    /// Rotation of the whole gauge about its normal, degrees clockwise as seen facing it
    /// (a gauge mounted slightly askew).
    pub roll_deg: f64,
    /// Dust and smudges on the cover glass, 0 clean .. 1 very dirty.
    pub glass_haze: f64,
    /// Whether the gauge has a cover glass at all.
    pub has_glass: bool,
}

/// The gauge's local axes in the world: `u` along face x (right), `v` along face y (down),
/// `n` out of the dial toward the viewer. Face point `(x_mm, y_mm)` at height `z_mm` above
/// the dial is `pivot + (x u + y v + z n) / 1000`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaugeFrame {
    /// Pivot, world frame, metres.
    pub pivot: Point3<f64>,
    /// Face x axis (right), unit.
    pub u: Vector3<f64>,
    /// Face y axis (down), unit.
    pub v: Vector3<f64>,
    /// Outward normal, unit.
    pub n: Vector3<f64>,
}

impl GaugeFrame {
    /// World point of a face point given in millimetres.
    pub fn world_from_face_mm(&self, x_mm: f64, y_mm: f64, z_mm: f64) -> Point3<f64> {
        self.pivot + (self.u * x_mm + self.v * y_mm + self.n * z_mm) / 1000.0
    }
}

impl PlacedGauge {
    /// The gauge's local frame.
    pub fn frame(&self) -> GaugeFrame {
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_deg.to_radians());
        // Unrotated: u = +X, v = -Z, n = -Y (facing the robot at -Y).
        let (u0, v0, n0) = (Vector3::x(), -Vector3::z(), -Vector3::y());
        // Tilt about the face's horizontal axis: positive turns the normal upward (+Z).
        let tilt =
            Rotation3::from_axis_angle(&Unit::new_normalize(u0), -self.tilt_deg.to_radians());
        // Roll about the normal: positive is clockwise as seen facing the dial.
        let roll =
            Rotation3::from_axis_angle(&Unit::new_normalize(n0), -self.roll_deg.to_radians());
        let r = yaw * tilt * roll;
        GaugeFrame {
            pivot: Point3::from(self.pivot_in_world),
            u: r * u0,
            v: r * v0,
            n: r * n0,
        }
    }
}

/// Everything the camera can see.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Walls, floor, cabinets, pipes, occluders.
    pub objects: Vec<SceneObject>,
    /// Gauges.
    pub gauges: Vec<PlacedGauge>,
    /// Light.
    pub lighting: Lighting,
}

/// Serde for [`Shape`] as a tagged table of plain arrays, so scenes can be saved as JSON.
mod shape_serde {
    use super::*;
    use serde::{Deserializer, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(tag = "kind", rename_all = "kebab-case")]
    enum ShapeData {
        Plane {
            origin: [f64; 3],
            u: [f64; 3],
            v: [f64; 3],
        },
        Rect {
            center: [f64; 3],
            u: [f64; 3],
            v: [f64; 3],
            half_u: f64,
            half_v: f64,
        },
        Annulus {
            center: [f64; 3],
            u: [f64; 3],
            v: [f64; 3],
            r_inner: f64,
            r_outer: f64,
            square: bool,
        },
        Cuboid {
            center: [f64; 3],
            axes: [[f64; 3]; 3],
            half: [f64; 3],
        },
        Tube {
            a: [f64; 3],
            b: [f64; 3],
            radius: f64,
        },
    }

    fn arr(v: &Vector3<f64>) -> [f64; 3] {
        [v.x, v.y, v.z]
    }

    fn pt(p: &Point3<f64>) -> [f64; 3] {
        [p.x, p.y, p.z]
    }

    pub fn serialize<S: Serializer>(shape: &Shape, s: S) -> Result<S::Ok, S::Error> {
        let data = match shape {
            Shape::Plane { origin, u, v } => ShapeData::Plane {
                origin: pt(origin),
                u: arr(u),
                v: arr(v),
            },
            Shape::Rect {
                center,
                u,
                v,
                half_u,
                half_v,
            } => ShapeData::Rect {
                center: pt(center),
                u: arr(u),
                v: arr(v),
                half_u: *half_u,
                half_v: *half_v,
            },
            Shape::Annulus {
                center,
                u,
                v,
                r_inner,
                r_outer,
                square,
            } => ShapeData::Annulus {
                center: pt(center),
                u: arr(u),
                v: arr(v),
                r_inner: *r_inner,
                r_outer: *r_outer,
                square: *square,
            },
            Shape::Cuboid { center, axes, half } => {
                let m = axes.matrix();
                ShapeData::Cuboid {
                    center: pt(center),
                    axes: [0, 1, 2].map(|c| [m[(0, c)], m[(1, c)], m[(2, c)]]),
                    half: arr(half),
                }
            }
            Shape::Tube { a, b, radius } => ShapeData::Tube {
                a: pt(a),
                b: pt(b),
                radius: *radius,
            },
        };
        data.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Shape, D::Error> {
        Ok(match ShapeData::deserialize(d)? {
            ShapeData::Plane { origin, u, v } => Shape::Plane {
                origin: origin.into(),
                u: u.into(),
                v: v.into(),
            },
            ShapeData::Rect {
                center,
                u,
                v,
                half_u,
                half_v,
            } => Shape::Rect {
                center: center.into(),
                u: u.into(),
                v: v.into(),
                half_u,
                half_v,
            },
            ShapeData::Annulus {
                center,
                u,
                v,
                r_inner,
                r_outer,
                square,
            } => Shape::Annulus {
                center: center.into(),
                u: u.into(),
                v: v.into(),
                r_inner,
                r_outer,
                square,
            },
            ShapeData::Cuboid { center, axes, half } => {
                let m = nalgebra::Matrix3::from_columns(&axes.map(Vector3::from));
                Shape::Cuboid {
                    center: center.into(),
                    axes: Rotation3::from_matrix_unchecked(m),
                    half: half.into(),
                }
            }
            ShapeData::Tube { a, b, radius } => Shape::Tube {
                a: a.into(),
                b: b.into(),
                radius,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gauge(yaw: f64, tilt: f64, roll: f64) -> PlacedGauge {
        PlacedGauge {
            spec: gaugebot_gauge::builtin("paper-type1").unwrap(),
            value: 0.5,
            pivot_in_world: [0.0, 2.5, 1.3],
            yaw_deg: yaw,
            tilt_deg: tilt,
            roll_deg: roll,
            glass_haze: 0.0,
            has_glass: true,
        }
    }

    #[test]
    fn unrotated_gauge_faces_the_robot() {
        let f = gauge(0.0, 0.0, 0.0).frame();
        assert!((f.n - (-Vector3::y())).norm() < 1e-12);
        assert!((f.u - Vector3::x()).norm() < 1e-12);
        assert!((f.v - (-Vector3::z())).norm() < 1e-12);
    }

    #[test]
    fn yaw_tilt_roll_turn_the_expected_way() {
        assert!(gauge(30.0, 0.0, 0.0).frame().n.x > 0.4);
        assert!(gauge(0.0, 20.0, 0.0).frame().n.z > 0.3);
        // Clockwise roll as seen facing: face "up" (-v) turns toward face "right" (+X).
        assert!((-gauge(0.0, 0.0, 10.0).frame().v).x > 0.15);
    }
}
