//! Ray-surface intersection for the few primitive shapes scenes are built from.

use nalgebra::{Point3, Rotation3, Vector3};

/// A ray `origin + t * dir`, `dir` of unit length.
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Start point, world frame.
    pub origin: Point3<f64>,
    /// Unit direction.
    pub dir: Vector3<f64>,
}

/// Where a ray meets a surface.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceHit {
    /// Ray parameter (distance, metres).
    pub t: f64,
    /// Unit normal facing the ray's origin.
    pub normal: Vector3<f64>,
    /// Surface coordinates, metres: the shape's own 2-D parametrisation.
    pub uv: [f64; 2],
}

/// A primitive shape, world frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// An infinite plane through `origin` spanned by unit axes `u` and `v`.
    Plane {
        /// A point on the plane; uv = (0, 0).
        origin: Point3<f64>,
        /// First in-plane axis, unit.
        u: Vector3<f64>,
        /// Second in-plane axis, unit, orthogonal to `u`.
        v: Vector3<f64>,
    },
    /// A rectangle `|u| <= half_u, |v| <= half_v` about `center`.
    Rect {
        /// Centre.
        center: Point3<f64>,
        /// First axis, unit.
        u: Vector3<f64>,
        /// Second axis, unit, orthogonal to `u`.
        v: Vector3<f64>,
        /// Half extent along `u`.
        half_u: f64,
        /// Half extent along `v`.
        half_v: f64,
    },
    /// A flat ring `r_inner <= r <= r_outer` about `center` (a disc when `r_inner` is 0),
    /// optionally with a square outline instead of the outer circle.
    Annulus {
        /// Centre.
        center: Point3<f64>,
        /// First axis, unit (uv = metres along `u` and `v`).
        u: Vector3<f64>,
        /// Second axis, unit.
        v: Vector3<f64>,
        /// Inner radius (hole).
        r_inner: f64,
        /// Outer radius, or half side when `square`.
        r_outer: f64,
        /// Outer outline is a square of side `2 r_outer`.
        square: bool,
    },
    /// A box with half extents `half` along the columns of `axes`.
    Cuboid {
        /// Centre.
        center: Point3<f64>,
        /// Orientation: columns are the box's axes.
        axes: Rotation3<f64>,
        /// Half extents along each axis.
        half: Vector3<f64>,
    },
    /// A finite cylinder from `a` to `b` (open tube, caps as separate shapes if wanted).
    Tube {
        /// One end of the axis.
        a: Point3<f64>,
        /// Other end of the axis.
        b: Point3<f64>,
        /// Radius.
        radius: f64,
    },
}

impl Shape {
    /// A sphere containing the shape: `(centre, radius)`, `None` for unbounded shapes.
    pub fn bounding_sphere(&self) -> Option<(Point3<f64>, f64)> {
        match self {
            Shape::Plane { .. } => None,
            Shape::Rect {
                center,
                half_u,
                half_v,
                ..
            } => Some((*center, half_u.hypot(*half_v))),
            Shape::Annulus {
                center,
                r_outer,
                square,
                ..
            } => Some((
                *center,
                if *square {
                    r_outer * 2f64.sqrt()
                } else {
                    *r_outer
                },
            )),
            Shape::Cuboid { center, half, .. } => Some((*center, half.norm())),
            Shape::Tube { a, b, radius } => {
                let mid = Point3::from((a.coords + b.coords) / 2.0);
                Some((mid, (b - a).norm() / 2.0 + radius))
            }
        }
    }

    /// The nearest intersection with `t` in `(t_min, t_max)`.
    pub fn intersect(&self, ray: &Ray, t_min: f64, t_max: f64) -> Option<SurfaceHit> {
        if let Some((c, r)) = self.bounding_sphere()
            && !ray_meets_sphere(ray, c, r, t_max)
        {
            return None;
        }
        match self {
            Shape::Plane { origin, u, v } => {
                let n = u.cross(v);
                let (t, uv) = plane_hit(ray, origin, u, v, &n)?;
                in_range(t, t_min, t_max).then(|| SurfaceHit {
                    t,
                    normal: facing(n, ray),
                    uv,
                })
            }
            Shape::Rect {
                center,
                u,
                v,
                half_u,
                half_v,
            } => {
                let n = u.cross(v);
                let (t, uv) = plane_hit(ray, center, u, v, &n)?;
                (in_range(t, t_min, t_max) && uv[0].abs() <= *half_u && uv[1].abs() <= *half_v)
                    .then(|| SurfaceHit {
                        t,
                        normal: facing(n, ray),
                        uv,
                    })
            }
            Shape::Annulus {
                center,
                u,
                v,
                r_inner,
                r_outer,
                square,
            } => {
                let n = u.cross(v);
                let (t, uv) = plane_hit(ray, center, u, v, &n)?;
                let r = uv[0].hypot(uv[1]);
                let inside_outer = if *square {
                    uv[0].abs() <= *r_outer && uv[1].abs() <= *r_outer
                } else {
                    r <= *r_outer
                };
                (in_range(t, t_min, t_max) && r >= *r_inner && inside_outer).then(|| SurfaceHit {
                    t,
                    normal: facing(n, ray),
                    uv,
                })
            }
            Shape::Cuboid { center, axes, half } => {
                cuboid_hit(ray, center, axes, half, t_min, t_max)
            }
            Shape::Tube { a, b, radius } => tube_hit(ray, a, b, *radius, t_min, t_max),
        }
    }
}

fn in_range(t: f64, t_min: f64, t_max: f64) -> bool {
    t > t_min && t < t_max
}

fn facing(n: Vector3<f64>, ray: &Ray) -> Vector3<f64> {
    if n.dot(&ray.dir) > 0.0 { -n } else { n }
}

fn ray_meets_sphere(ray: &Ray, c: Point3<f64>, r: f64, t_max: f64) -> bool {
    let oc = c - ray.origin;
    let along = oc.dot(&ray.dir);
    let d2 = oc.norm_squared() - along * along;
    if d2 > r * r {
        return false;
    }
    // The sphere must not lie wholly behind the origin or beyond t_max.
    along + r > 0.0 && along - r < t_max
}

fn plane_hit(
    ray: &Ray,
    origin: &Point3<f64>,
    u: &Vector3<f64>,
    v: &Vector3<f64>,
    n: &Vector3<f64>,
) -> Option<(f64, [f64; 2])> {
    let denom = n.dot(&ray.dir);
    if denom.abs() < 1e-12 {
        return None;
    }
    let t = (origin - ray.origin).dot(n) / denom;
    let p = ray.origin + ray.dir * t - origin;
    Some((t, [p.dot(u), p.dot(v)]))
}

fn cuboid_hit(
    ray: &Ray,
    center: &Point3<f64>,
    axes: &Rotation3<f64>,
    half: &Vector3<f64>,
    t_min: f64,
    t_max: f64,
) -> Option<SurfaceHit> {
    let inv = axes.inverse();
    let o = inv * (ray.origin - center);
    let d = inv * ray.dir;
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut near_axis = 0;
    let mut far_axis = 0;
    for i in 0..3 {
        if d[i].abs() < 1e-12 {
            if o[i].abs() > half[i] {
                return None;
            }
            continue;
        }
        let t1 = (-half[i] - o[i]) / d[i];
        let t2 = (half[i] - o[i]) / d[i];
        let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
        if lo > t_near {
            t_near = lo;
            near_axis = i;
        }
        if hi < t_far {
            t_far = hi;
            far_axis = i;
        }
    }
    if t_near > t_far {
        return None;
    }
    let (t, axis) = if in_range(t_near, t_min, t_max) {
        (t_near, near_axis)
    } else if in_range(t_far, t_min, t_max) {
        (t_far, far_axis)
    } else {
        return None;
    };
    let p = o + d * t;
    let mut local_n = Vector3::zeros();
    local_n[axis] = p[axis].signum();
    let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
    Some(SurfaceHit {
        t,
        normal: facing(axes * local_n, ray),
        uv: [p[a1], p[a2]],
    })
}

fn tube_hit(
    ray: &Ray,
    a: &Point3<f64>,
    b: &Point3<f64>,
    radius: f64,
    t_min: f64,
    t_max: f64,
) -> Option<SurfaceHit> {
    let axis_vec = b - a;
    let len = axis_vec.norm();
    let w = axis_vec / len;
    let oc = ray.origin - a;
    let d_perp = ray.dir - w * ray.dir.dot(&w);
    let o_perp = oc - w * oc.dot(&w);
    let qa = d_perp.norm_squared();
    if qa < 1e-14 {
        return None;
    }
    let qb = 2.0 * d_perp.dot(&o_perp);
    let qc = o_perp.norm_squared() - radius * radius;
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    for t in [(-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)] {
        if !in_range(t, t_min, t_max) {
            continue;
        }
        let p = ray.origin + ray.dir * t;
        let s = (p - a).dot(&w);
        if !(0.0..=len).contains(&s) {
            continue;
        }
        let radial = (p - a) - w * s;
        // Angle around the axis, as arc length, for texturing.
        let any_perp = if w.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = (any_perp - w * any_perp.dot(&w)).normalize();
        let e2 = w.cross(&e1);
        let phi = radial.dot(&e2).atan2(radial.dot(&e1));
        return Some(SurfaceHit {
            t,
            normal: facing(radial / radius, ray),
            uv: [s, phi * radius],
        });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f64; 3], d: [f64; 3]) -> Ray {
        Ray {
            origin: Point3::from(o),
            dir: Vector3::from(d).normalize(),
        }
    }

    #[test]
    fn rect_is_hit_inside_only() {
        let r = Shape::Rect {
            center: Point3::new(0.0, 2.0, 1.0),
            u: Vector3::x(),
            v: -Vector3::z(),
            half_u: 0.5,
            half_v: 0.25,
        };
        let hit = r
            .intersect(&ray([0.2, 0.0, 1.1], [0.0, 1.0, 0.0]), 0.0, 10.0)
            .unwrap();
        assert!((hit.t - 2.0).abs() < 1e-12);
        assert!((hit.uv[0] - 0.2).abs() < 1e-12 && (hit.uv[1] + 0.1).abs() < 1e-12);
        assert!(hit.normal.y < 0.0);
        assert!(
            r.intersect(&ray([0.7, 0.0, 1.0], [0.0, 1.0, 0.0]), 0.0, 10.0)
                .is_none()
        );
    }

    #[test]
    fn annulus_has_a_hole() {
        let a = Shape::Annulus {
            center: Point3::new(0.0, 1.0, 0.0),
            u: Vector3::x(),
            v: -Vector3::z(),
            r_inner: 0.1,
            r_outer: 0.2,
            square: false,
        };
        assert!(
            a.intersect(&ray([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0, 9.0)
                .is_none()
        );
        assert!(
            a.intersect(&ray([0.15, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0, 9.0)
                .is_some()
        );
        assert!(
            a.intersect(&ray([0.18, 0.0, 0.18], [0.0, 1.0, 0.0]), 0.0, 9.0)
                .is_none()
        );
    }

    #[test]
    fn cuboid_and_tube_give_outward_normals() {
        let c = Shape::Cuboid {
            center: Point3::new(0.0, 3.0, 0.0),
            axes: Rotation3::identity(),
            half: Vector3::new(1.0, 0.5, 1.0),
        };
        let hit = c
            .intersect(&ray([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0, 9.0)
            .unwrap();
        assert!((hit.t - 2.5).abs() < 1e-12 && hit.normal.y < -0.99);
        let t = Shape::Tube {
            a: Point3::new(-1.0, 2.0, 0.0),
            b: Point3::new(1.0, 2.0, 0.0),
            radius: 0.1,
        };
        let hit = t
            .intersect(&ray([0.0, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0, 9.0)
            .unwrap();
        assert!((hit.t - 1.9).abs() < 1e-9 && hit.normal.y < -0.99);
        assert!(
            t.intersect(&ray([1.5, 0.0, 0.0], [0.0, 1.0, 0.0]), 0.0, 9.0)
                .is_none()
        );
    }
}
