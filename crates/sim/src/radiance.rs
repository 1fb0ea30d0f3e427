//! Linear-light RGB images: what the optics deliver to the sensor, before the camera's
//! effects turn them into an 8-bit picture.

/// A linear-light RGB image, row-major, one `[r, g, b]` per pixel. 1.0 is the radiance that
/// a correctly exposed white surface gives; brighter values (glare) are allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct RadianceImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Pixels, `width * height`, row-major.
    pub pixels: Vec<[f32; 3]>,
}

impl RadianceImage {
    /// A black image.
    pub fn new(width: u32, height: u32) -> RadianceImage {
        RadianceImage {
            width,
            height,
            pixels: vec![[0.0; 3]; width as usize * height as usize],
        }
    }

    /// The pixel at column `x`, row `y`.
    pub fn get(&self, x: u32, y: u32) -> [f32; 3] {
        self.pixels[y as usize * self.width as usize + x as usize]
    }

    /// A mutable reference to the pixel at column `x`, row `y`.
    pub fn get_mut(&mut self, x: u32, y: u32) -> &mut [f32; 3] {
        &mut self.pixels[y as usize * self.width as usize + x as usize]
    }
}

/// sRGB transfer function: linear light in `[0, 1]` to encoded `[0, 1]`.
pub fn srgb_from_linear(v: f32) -> f32 {
    let v = v.clamp(0.0, 1.0);
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// Inverse sRGB transfer function: encoded `[0, 1]` to linear light.
pub fn linear_from_srgb(v: f32) -> f32 {
    if v <= 0.040_45 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips() {
        for i in 0..=255 {
            let e = i as f32 / 255.0;
            assert!((srgb_from_linear(linear_from_srgb(e)) - e).abs() < 1e-5);
        }
    }
}
