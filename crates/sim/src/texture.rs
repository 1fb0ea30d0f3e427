//! Mip-mapped textures in linear light, sampled with trilinear filtering so that a dial
//! seen from 5 m (a few dozen pixels) and one filling the frame both look right.

use image::RgbaImage;

use crate::radiance::linear_from_srgb;

/// One mip level: premultiplied linear RGBA, row-major.
#[derive(Debug, Clone)]
struct Level {
    width: usize,
    height: usize,
    texels: Vec<[f32; 4]>,
}

/// A texture with its mip pyramid. Coordinates are texel units of level 0 (continuous:
/// texel `(i, j)` covers `[i, i+1) x [j, j+1)`); outside the texture the texture is
/// transparent.
#[derive(Debug, Clone)]
pub struct Texture {
    levels: Vec<Level>,
}

impl Texture {
    /// Builds a texture from an sRGB(A) image (alpha not premultiplied, as PNG stores it).
    pub fn from_rgba(image: &RgbaImage) -> Texture {
        let lut: Vec<f32> = (0..256)
            .map(|i| linear_from_srgb(i as f32 / 255.0))
            .collect();
        let texels = image
            .pixels()
            .map(|p| {
                let a = p[3] as f32 / 255.0;
                [
                    lut[p[0] as usize] * a,
                    lut[p[1] as usize] * a,
                    lut[p[2] as usize] * a,
                    a,
                ]
            })
            .collect();
        let mut levels = vec![Level {
            width: image.width() as usize,
            height: image.height() as usize,
            texels,
        }];
        while let Some(next) = levels.last().and_then(downsample) {
            levels.push(next);
        }
        Texture { levels }
    }

    /// Width of level 0, texels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Height of level 0, texels.
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// Premultiplied linear RGBA at `(u, v)` (level-0 texels) for a pixel footprint of
    /// `footprint` texels: trilinear between the two nearest mip levels.
    pub fn sample(&self, u: f64, v: f64, footprint: f64) -> [f32; 4] {
        let lod = footprint
            .max(1.0)
            .log2()
            .min((self.levels.len() - 1) as f64);
        let l0 = lod.floor() as usize;
        let t = (lod - l0 as f64) as f32;
        let a = self.sample_level(l0, u, v);
        if t <= 0.0 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.sample_level(l0 + 1, u, v);
        std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t)
    }

    fn sample_level(&self, level: usize, u: f64, v: f64) -> [f32; 4] {
        let lv = &self.levels[level];
        let scale = (1u64 << level) as f64;
        // Texel centres sit at half-integers.
        let x = u / scale - 0.5;
        let y = v / scale - 0.5;
        let x0 = x.floor();
        let y0 = y.floor();
        let fx = (x - x0) as f32;
        let fy = (y - y0) as f32;
        let fetch = |xi: f64, yi: f64| -> [f32; 4] {
            if xi < 0.0 || yi < 0.0 || xi >= lv.width as f64 || yi >= lv.height as f64 {
                [0.0; 4]
            } else {
                lv.texels[yi as usize * lv.width + xi as usize]
            }
        };
        let p00 = fetch(x0, y0);
        let p10 = fetch(x0 + 1.0, y0);
        let p01 = fetch(x0, y0 + 1.0);
        let p11 = fetch(x0 + 1.0, y0 + 1.0);
        std::array::from_fn(|i| {
            let top = p00[i] + (p10[i] - p00[i]) * fx;
            let bottom = p01[i] + (p11[i] - p01[i]) * fx;
            top + (bottom - top) * fy
        })
    }
}

/// Box-filters a level to half size; `None` once a side would reach zero.
fn downsample(level: &Level) -> Option<Level> {
    if level.width < 2 || level.height < 2 {
        return None;
    }
    let width = level.width / 2;
    let height = level.height / 2;
    let mut texels = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let at = |dx: usize, dy: usize| level.texels[(2 * y + dy) * level.width + 2 * x + dx];
            let (a, b, c, d) = (at(0, 0), at(1, 0), at(0, 1), at(1, 1));
            texels.push(std::array::from_fn(|i| (a[i] + b[i] + c[i] + d[i]) * 0.25));
        }
    }
    Some(Level {
        width,
        height,
        texels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(size: u32) -> RgbaImage {
        RgbaImage::from_fn(size, size, |x, y| {
            if (x + y) % 2 == 0 {
                image::Rgba([255, 255, 255, 255])
            } else {
                image::Rgba([0, 0, 0, 255])
            }
        })
    }

    #[test]
    fn texel_centres_sample_exactly() {
        let t = Texture::from_rgba(&checker(8));
        assert_eq!(t.sample(0.5, 0.5, 1.0)[0], 1.0);
        assert_eq!(t.sample(1.5, 0.5, 1.0)[0], 0.0);
    }

    #[test]
    fn wide_footprint_averages_a_checker() {
        let t = Texture::from_rgba(&checker(64));
        let s = t.sample(32.0, 32.0, 16.0);
        assert!((s[0] - 0.5).abs() < 0.02, "{s:?}");
        assert_eq!(s[3], 1.0);
    }

    #[test]
    fn outside_is_transparent() {
        let t = Texture::from_rgba(&checker(8));
        assert_eq!(t.sample(-3.0, 4.0, 1.0), [0.0; 4]);
    }
}
