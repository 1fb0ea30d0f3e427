//! Relative illumination (vignetting) and exposure gain: the light-level changes between the
//! scene's radiance and the charge the sensor collects.

use rayon::prelude::*;

use crate::radiance::RadianceImage;

/// Corner illumination at vignetting strength 1, relative to the principal point.
pub const CORNER_ILLUMINATION_AT_FULL_STRENGTH: f64 = 0.6;

/// A cos⁴-like relative illumination falloff around the principal point.
///
/// The factor at a point `r` pixels from the principal point is
/// `1 / (1 + strength · k² · (r / half_diagonal)²)²`, which is the cos⁴ law of a lens whose
/// field angle θ has `tan θ = k · r / half_diagonal`. `k² = 1/√0.6 − 1` makes the corners of an
/// image centred on its principal point receive
/// [`CORNER_ILLUMINATION_AT_FULL_STRENGTH`] (60 %) at strength 1. Pixel `(i, j)` covers
/// `[i, i+1) × [j, j+1)`, so its centre is `(i + 0.5, j + 0.5)`.
///
/// ```
/// use gaugebot_sim::sensor::Vignetting;
/// let v = Vignetting::new(800, 600, 1.0, None);
/// assert!((v.factor_at([400.0, 300.0]) - 1.0).abs() < 1e-12);
/// assert!((v.factor_at([0.0, 0.0]) - 0.6).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vignetting {
    /// 0 = none, 1 = corners at 60 %.
    pub strength: f64,
    /// Centre of the falloff, pixels.
    pub principal_point_px: [f64; 2],
    /// Distance from the image centre to a corner, pixels: the falloff's length scale.
    pub half_diagonal_px: f64,
}

impl Vignetting {
    /// The falloff of a `width × height` image; `principal_point_px: None` means the image
    /// centre `(width/2, height/2)`.
    pub fn new(
        width: u32,
        height: u32,
        strength: f64,
        principal_point_px: Option<[f64; 2]>,
    ) -> Vignetting {
        let (w, h) = (f64::from(width), f64::from(height));
        Vignetting {
            strength,
            principal_point_px: principal_point_px.unwrap_or([w / 2.0, h / 2.0]),
            half_diagonal_px: (w * w + h * h).sqrt() / 2.0,
        }
    }

    /// `k²` of the cos⁴ law at strength 1.
    fn k2() -> f64 {
        1.0 / CORNER_ILLUMINATION_AT_FULL_STRENGTH.sqrt() - 1.0
    }

    /// `strength · k² / half_diagonal²`: the falloff per squared pixel of distance.
    fn per_px2(&self) -> f64 {
        self.strength * Vignetting::k2()
            / (self.half_diagonal_px * self.half_diagonal_px).max(1e-12)
    }

    /// Relative illumination (1 at the principal point) at `point_in_image`, pixels.
    pub fn factor_at(&self, point_in_image: [f64; 2]) -> f64 {
        let dx = point_in_image[0] - self.principal_point_px[0];
        let dy = point_in_image[1] - self.principal_point_px[1];
        let t = 1.0 + self.per_px2() * (dx * dx + dy * dy);
        1.0 / (t * t)
    }

    /// The factors at the centres of the pixels `(0 .. factors.len(), row)`, written into
    /// `factors`: [`factor_at`](Self::factor_at) for a whole row at once.
    pub fn factors_in_row(&self, row: usize, factors: &mut [f32]) {
        let c = self.per_px2();
        let dy = row as f64 + 0.5 - self.principal_point_px[1];
        let base = 1.0 + c * dy * dy;
        for (x, f) in factors.iter_mut().enumerate() {
            let dx = x as f64 + 0.5 - self.principal_point_px[0];
            let t = base + c * dx * dx;
            *f = (1.0 / (t * t)) as f32;
        }
    }
}

/// Multiplies each pixel by the [`Vignetting`] factor at its centre, in place.
///
/// # Panics
///
/// If `image.pixels.len()` is not `width * height`.
pub fn vignette_mut(
    image: &mut RadianceImage,
    strength: f64,
    principal_point_px: Option<[f64; 2]>,
) {
    let w = image.width as usize;
    assert_eq!(
        image.pixels.len(),
        w * image.height as usize,
        "RadianceImage size mismatch"
    );
    if strength == 0.0 || w == 0 {
        return;
    }
    let v = Vignetting::new(image.width, image.height, strength, principal_point_px);
    image.pixels.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; w],
        |factors, (y, row)| {
            v.factors_in_row(y, factors);
            for (p, f) in row.iter_mut().zip(factors.iter()) {
                for c in p.iter_mut() {
                    *c *= f;
                }
            }
        },
    );
}

/// [`vignette_mut`] on a copy.
pub fn vignette(
    image: &RadianceImage,
    strength: f64,
    principal_point_px: Option<[f64; 2]>,
) -> RadianceImage {
    let mut out = image.clone();
    vignette_mut(&mut out, strength, principal_point_px);
    out
}

/// Scales radiance by `2^exposure_ev` in place (+1 EV = twice the light: a longer exposure or
/// a wider aperture, applied before the sensor noise, so it also improves the signal-to-noise
/// ratio).
pub fn expose_mut(image: &mut RadianceImage, exposure_ev: f64) {
    if exposure_ev == 0.0 {
        return;
    }
    let gain = exposure_ev.exp2() as f32;
    image.pixels.par_iter_mut().for_each(|p| {
        for c in p.iter_mut() {
            *c *= gain;
        }
    });
}

/// [`expose_mut`] on a copy.
pub fn expose(image: &RadianceImage, exposure_ev: f64) -> RadianceImage {
    let mut out = image.clone();
    expose_mut(&mut out, exposure_ev);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vignetting_darkens_corners_by_the_expected_factor() {
        let (w, h) = (160u32, 90u32);
        let mut image = RadianceImage::new(w, h);
        image.pixels.fill([0.5; 3]);
        let out = vignette(&image, 1.0, None);
        let centre = out.get(w / 2, h / 2)[0] / 0.5;
        assert!(centre > 0.999, "{centre}");
        let v = Vignetting::new(w, h, 1.0, None);
        let mut row = vec![0.0; w as usize];
        v.factors_in_row(7, &mut row);
        for (x, f) in row.iter().enumerate() {
            let expected = v.factor_at([x as f64 + 0.5, 7.5]);
            assert!((f64::from(*f) - expected).abs() < 1e-6);
        }
        for (x, y) in [(0, 0), (w - 1, 0), (0, h - 1), (w - 1, h - 1)] {
            let corner = out.get(x, y)[0] / 0.5;
            let expected = v.factor_at([f64::from(x) + 0.5, f64::from(y) + 0.5]) as f32;
            assert!((corner - expected).abs() < 1e-6);
            // The corner pixel's centre is half a pixel inside the true corner.
            assert!((corner - 0.6).abs() < 0.01, "{corner}");
        }
        let half = vignette(&image, 0.5, None).get(0, 0)[0] / 0.5;
        assert!(half > 0.6 && half < 1.0);
        assert_eq!(vignette(&image, 0.0, None), image);
    }

    #[test]
    fn vignetting_follows_the_principal_point() {
        let v = Vignetting::new(100, 100, 1.0, Some([20.0, 30.0]));
        assert!((v.factor_at([20.0, 30.0]) - 1.0).abs() < 1e-12);
        assert!(v.factor_at([0.0, 30.0]) > v.factor_at([40.0, 0.0]));
    }

    #[test]
    fn one_stop_doubles_radiance() {
        let mut image = RadianceImage::new(3, 2);
        image.pixels.fill([0.1, 0.3, 7.0]);
        let out = expose(&image, 1.0);
        assert!(out.pixels.iter().all(|p| *p == [0.2, 0.6, 14.0]));
        let back = expose(&out, -1.0);
        assert_eq!(back, image);
    }
}
