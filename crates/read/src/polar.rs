//! Polar sampling of the dial in its front view: the image is sampled on a grid of angles
//! (project convention: degrees clockwise from 12 o'clock) and radii (millimetres on the
//! dial) through the image-from-face mapping, so every later stage works on an unwrapped,
//! perspective-free dial without warping the whole image.

use gaugebot_geometry::{Homography, RayMap};
use image::RgbImage;

use crate::gray::GrayF32;

/// A polar grid of samples: `columns` angles by `rows` radii, row-major by radius.
#[derive(Debug, Clone)]
pub struct PolarImage {
    /// Angle of column 0, degrees.
    pub start_deg: f64,
    /// Angle step between columns, degrees (positive).
    pub step_deg: f64,
    /// Number of angle columns.
    pub columns: usize,
    /// Radius of each row, millimetres from the pivot.
    pub radii_mm: Vec<f64>,
    /// `rows * columns` samples, `None` where the ray leaves the image.
    pub samples: PolarSamples,
}

/// The samples of a polar grid: colours, or only their brightness where that is all a
/// stage looks at (a third of the sampling's work).
#[derive(Debug, Clone)]
pub enum PolarSamples {
    /// Linear RGB in `[0, 1]`.
    Rgb(Vec<Option<[f32; 3]>>),
    /// Rec. 601 luma in `[0, 1]` (as [`crate::gray::gray_from_rgb`]).
    Luma(Vec<Option<f32>>),
}

impl PolarImage {
    /// Angle of a column, degrees.
    pub fn angle_deg(&self, column: f64) -> f64 {
        self.start_deg + column * self.step_deg
    }

    /// The sample at `(row, column)` (a grey one where only luma was sampled).
    pub fn at(&self, row: usize, column: usize) -> Option<[f32; 3]> {
        let i = row * self.columns + column;
        match &self.samples {
            PolarSamples::Rgb(s) => s[i],
            PolarSamples::Luma(s) => s[i].map(|l| [l; 3]),
        }
    }

    /// The luma of the sample at `(row, column)`.
    pub fn luma_at(&self, row: usize, column: usize) -> Option<f32> {
        let i = row * self.columns + column;
        match &self.samples {
            PolarSamples::Rgb(s) => s[i].map(crate::pointer::luma),
            PolarSamples::Luma(s) => s[i],
        }
    }

    /// The luma of a whole row.
    pub fn luma_row(&self, row: usize) -> Vec<Option<f32>> {
        let range = row * self.columns..(row + 1) * self.columns;
        match &self.samples {
            PolarSamples::Rgb(s) => s[range]
                .iter()
                .map(|p| p.map(crate::pointer::luma))
                .collect(),
            PolarSamples::Luma(s) => s[range].to_vec(),
        }
    }

    /// Number of radius rows.
    pub fn rows(&self) -> usize {
        self.radii_mm.len()
    }
}

/// An image as polar grids sample it: its colours, and its grey (Rec. 601 luma, as
/// [`crate::gray::gray_from_rgb`] makes it) for grids that look at brightness only.
#[derive(Debug, Clone, Copy)]
pub struct PolarSource<'a> {
    /// The colour image.
    pub rgb: &'a RgbImage,
    /// Its grey version, the same size.
    pub gray: &'a GrayF32,
}

/// Maps front-view millimetres (x right, y down from the pivot) to image pixels.
#[derive(Debug, Clone, Copy)]
pub struct FaceToImage {
    /// Homography from face millimetres to image pixels.
    pub image_from_face_mm: Homography,
}

impl FaceToImage {
    /// Image pixel of the dial point at `angle_deg`, `radius_mm`.
    pub fn pixel(&self, angle_deg: f64, radius_mm: f64) -> Option<[f64; 2]> {
        let a = angle_deg.to_radians();
        self.image_from_face_mm
            .apply([radius_mm * a.sin(), -radius_mm * a.cos()])
    }

    /// Minor over major axis of the ellipse the dial's circle maps to near the pivot (1 for
    /// a dial seen face on).
    pub fn axis_ratio(&self) -> f64 {
        self.image_from_face_mm
            .squeeze_at([0.0, 0.0])
            .map_or(1.0, |(squeeze, _)| squeeze)
    }

    /// Image pixels per face millimetre at the pivot (the root of the linear part's
    /// determinant: the mean scale of a map that squeezes one axis).
    pub fn px_per_mm(&self) -> f64 {
        let m = self.image_from_face_mm.0;
        (m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)]).abs().sqrt()
    }

    /// The same map shifted in the image so that the pivot (face origin) lands on `pivot_px`;
    /// unchanged if the pivot maps to infinity.
    pub fn with_pivot_at(self, pivot_px: [f64; 2]) -> FaceToImage {
        let Some(now) = self.image_from_face_mm.apply([0.0, 0.0]) else {
            return self;
        };
        FaceToImage {
            image_from_face_mm: Homography::translation(pivot_px[0] - now[0], pivot_px[1] - now[1])
                .compose(&self.image_from_face_mm),
        }
    }
}

/// Samples `source` on a polar grid through `map`: colours, or only luma where
/// `colour` is false.
pub fn sample_polar(
    source: PolarSource,
    colour: bool,
    map: &FaceToImage,
    start_deg: f64,
    step_deg: f64,
    columns: usize,
    radii_mm: &[f64],
) -> PolarImage {
    let rays = PolarRays::new(map, start_deg, step_deg, columns);
    if colour {
        rays.sample(source.rgb, radii_mm)
    } else {
        rays.sample_luma(source.gray, radii_mm)
    }
}

/// The columns' rays of a polar grid through a map, prepared once for grids that differ
/// only in their radii (every row of a grid shares them too).
pub struct PolarRays {
    start_deg: f64,
    step_deg: f64,
    rays: Vec<RayMap>,
}

impl PolarRays {
    /// The rays of `columns` angles from `start_deg` by `step_deg` through `map`.
    pub fn new(map: &FaceToImage, start_deg: f64, step_deg: f64, columns: usize) -> PolarRays {
        let rays = (0..columns)
            .map(|c| {
                let (sin, cos) = (start_deg + c as f64 * step_deg).to_radians().sin_cos();
                map.image_from_face_mm.along_ray([sin, -cos])
            })
            .collect();
        PolarRays {
            start_deg,
            step_deg,
            rays,
        }
    }

    /// `image` sampled along the rays at `radii_mm`.
    pub fn sample(&self, image: &RgbImage, radii_mm: &[f64]) -> PolarImage {
        let mut samples = Vec::with_capacity(self.rays.len() * radii_mm.len());
        for &r in radii_mm {
            samples.extend(
                self.rays
                    .iter()
                    .map(|ray| ray.at(r).and_then(|p| bilinear_rgb(image, p))),
            );
        }
        PolarImage {
            start_deg: self.start_deg,
            step_deg: self.step_deg,
            columns: self.rays.len(),
            radii_mm: radii_mm.to_vec(),
            samples: PolarSamples::Rgb(samples),
        }
    }

    /// The grey `gray` sampled along the rays at `radii_mm`: the luma [`Self::sample`]
    /// would give (to rounding), from one channel instead of three.
    pub fn sample_luma(&self, gray: &GrayF32, radii_mm: &[f64]) -> PolarImage {
        let mut samples = Vec::with_capacity(self.rays.len() * radii_mm.len());
        for &r in radii_mm {
            samples.extend(self.rays.iter().map(|ray| {
                ray.at(r)
                    .and_then(|p| crate::gray::sample_bilinear(gray, p[0], p[1]))
            }));
        }
        PolarImage {
            start_deg: self.start_deg,
            step_deg: self.step_deg,
            columns: self.rays.len(),
            radii_mm: radii_mm.to_vec(),
            samples: PolarSamples::Luma(samples),
        }
    }
}

/// Bilinear RGB sample in `[0, 1]` at continuous pixel coordinates; `None` outside.
#[inline]
pub fn bilinear_rgb(image: &RgbImage, p: [f64; 2]) -> Option<[f32; 3]> {
    let (w, h) = image.dimensions();
    let fx = p[0] - 0.5;
    let fy = p[1] - 0.5;
    if !(fx >= 0.0 && fy >= 0.0 && fx <= (w - 1) as f64 && fy <= (h - 1) as f64) {
        return None;
    }
    // Through `i32`, as in `crate::gray::sample_bilinear`.
    let x0 = (fx as i32 as usize).min((w as usize).saturating_sub(2));
    let y0 = (fy as i32 as usize).min((h as usize).saturating_sub(2));
    let tx = (fx - x0 as f64) as f32;
    let ty = (fy - y0 as f64) as f32;
    // Straight from the raw buffer: the two pixels of each row in one slice (an image one
    // pixel wide or high repeats its edge).
    let (w, h) = (w as usize, h as usize);
    let raw = image.as_raw();
    let pair = |y: usize| -> [f32; 6] {
        let i = (y * w + x0) * 3;
        if w >= 2 {
            let px: &[u8; 6] = raw[i..i + 6].try_into().expect("six bytes");
            px.map(f32::from)
        } else {
            let px: &[u8; 3] = raw[i..i + 3].try_into().expect("three bytes");
            [px[0], px[1], px[2], px[0], px[1], px[2]].map(f32::from)
        }
    };
    let (upper, lower) = (pair(y0), pair((y0 + 1).min(h - 1)));
    Some(std::array::from_fn(|i| {
        let top = upper[i] * (1.0 - tx) + upper[i + 3] * tx;
        let bottom = lower[i] * (1.0 - tx) + lower[i + 3] * tx;
        (top * (1.0 - ty) + bottom * ty) / 255.0
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_scale_maps_angles_the_project_way() {
        // 10 px per mm, pivot at (100, 100).
        let map = FaceToImage {
            image_from_face_mm: Homography::translation(100.0, 100.0)
                .compose(&Homography::scaling(10.0, 10.0)),
        };
        let up = map.pixel(0.0, 5.0).unwrap();
        assert!((up[0] - 100.0).abs() < 1e-9 && (up[1] - 50.0).abs() < 1e-9);
        let right = map.pixel(90.0, 5.0).unwrap();
        assert!((right[0] - 150.0).abs() < 1e-9 && (right[1] - 100.0).abs() < 1e-9);
    }

    #[test]
    fn luma_samples_are_the_colour_samples_luma() {
        let img = RgbImage::from_fn(40, 30, |x, y| {
            image::Rgb([(x * 6) as u8, (y * 8 + x) as u8, ((x * y) % 256) as u8])
        });
        let gray = crate::gray::gray_from_rgb(&img);
        let map = FaceToImage {
            image_from_face_mm: Homography::translation(20.0, 15.0)
                .compose(&Homography::scaling(1.5, 1.2)),
        };
        let rays = PolarRays::new(&map, -180.0, 7.5, 48);
        let radii = [0.0, 3.3, 8.0, 11.0, 30.0];
        let (colour, grey) = (rays.sample(&img, &radii), rays.sample_luma(&gray, &radii));
        let mut outside = 0;
        for r in 0..radii.len() {
            let row = grey.luma_row(r);
            for (c, &in_row) in row.iter().enumerate() {
                match (colour.luma_at(r, c), grey.luma_at(r, c)) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).abs() < 1e-5, "({r}, {c}): {a} vs {b}");
                        assert_eq!(grey.at(r, c), Some([b; 3]), "a grey sample's colour");
                    }
                    (None, None) => outside += 1,
                    other => panic!("({r}, {c}): {other:?}"),
                }
                assert_eq!(in_row, grey.luma_at(r, c));
            }
        }
        // The outermost ring leaves the image, the inner ones do not.
        assert_eq!(outside, 48, "only the 30 mm ring falls outside");
    }

    #[test]
    fn samples_outside_are_none() {
        let img = RgbImage::from_pixel(10, 10, image::Rgb([255, 0, 0]));
        assert_eq!(bilinear_rgb(&img, [5.0, 5.0]), Some([1.0, 0.0, 0.0]));
        assert_eq!(bilinear_rgb(&img, [-1.0, 5.0]), None);
        assert_eq!(bilinear_rgb(&img, [5.0, 9.9]), None);
    }

    #[test]
    fn bilinear_weighs_the_four_neighbours() {
        let img = RgbImage::from_fn(3, 2, |x, y| {
            image::Rgb([(x * 100) as u8, (y * 200) as u8, 50])
        });
        // Between pixel centres (0.5, 0.5) and (1.5, 1.5): a quarter of the way in x, half in y.
        let [r, g, b] = bilinear_rgb(&img, [0.75, 1.0]).unwrap();
        assert!((r - 25.0 / 255.0).abs() < 1e-6, "{r}");
        assert!((g - 100.0 / 255.0).abs() < 1e-6, "{g}");
        assert!((b - 50.0 / 255.0).abs() < 1e-6, "{b}");
        // An image one pixel wide repeats its column.
        let thin = RgbImage::from_fn(1, 2, |_, y| image::Rgb([0, (y * 200) as u8, 0]));
        let [_, g, _] = bilinear_rgb(&thin, [0.5, 1.0]).unwrap();
        assert!((g - 100.0 / 255.0).abs() < 1e-6, "{g}");
    }
}
