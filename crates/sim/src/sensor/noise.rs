//! Sensor noise in linear light: shot noise, read noise, pixel response non-uniformity, and
//! clipping at the full well.

use std::sync::OnceLock;

use rayon::prelude::*;

use crate::radiance::RadianceImage;
use crate::rng::{Rng, mix64};

/// Fraction of the full well that radiance 1.0 (a correctly exposed white) fills; the rest is
/// highlight headroom, so the sensor clips at radiance `1 / 0.8 = 1.25`.
pub const WHITE_FRACTION_OF_FULL_WELL: f64 = 0.8;

/// Seed of the fixed PRNU pattern: it belongs to the simulated sensor, not to a frame, so it
/// is the same in every capture of the same size.
pub const PRNU_PATTERN_SEED: u64 = 0x5052_4e55_7061_7474;

/// Mixed into the caller's seed so that frame noise never correlates with other streams
/// drawn from the same seed (scene layout, textures).
const NOISE_SEED_SALT: u64 = 0x6e6f_6973_655f_7631;

/// The sensor's noise parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// Full-well capacity, electrons; radiance 1.0 collects
    /// `full_well_e * WHITE_FRACTION_OF_FULL_WELL`. Must be positive.
    pub full_well_e: f64,
    /// Read noise, electrons RMS.
    pub read_noise_e: f64,
    /// Pixel response non-uniformity: standard deviation of the fixed per-pixel gain
    /// (0.005 = 0.5 %).
    pub prnu: f64,
}

impl NoiseModel {
    /// Electrons collected per unit of radiance.
    pub fn electrons_per_unit(&self) -> f64 {
        self.full_well_e * WHITE_FRACTION_OF_FULL_WELL
    }

    /// Radiance at which the well is full and the sensor clips (1.25).
    pub fn saturation(&self) -> f64 {
        1.0 / WHITE_FRACTION_OF_FULL_WELL
    }

    /// The predicted noise standard deviation of a pixel receiving `radiance` (in radiance
    /// units, before clipping): shot noise, read noise and PRNU added in quadrature.
    pub fn std_dev(&self, radiance: f64) -> f64 {
        let e = radiance.max(0.0) * self.electrons_per_unit();
        let var_e = e + self.read_noise_e * self.read_noise_e + (self.prnu * e).powi(2);
        var_e.sqrt() / self.electrons_per_unit()
    }
}

/// Bits of randomness per normal sample: 3 samples (one pixel) come from one 64-bit draw.
const NORMAL_TABLE_BITS: u32 = 12;

/// Standard normal quantiles at `(i + 0.5) / 4096`, rescaled to exactly unit variance: a
/// table lookup turns 12 random bits into a normal sample (tails end at ±3.7 σ, which sensor
/// noise never shows), several times faster than Box–Muller.
fn normal_table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let len = 1usize << NORMAL_TABLE_BITS;
        // The normal CDF on a fine grid (trapezoid rule), inverted by linear interpolation.
        let (lo, step) = (-8.0f64, 1e-3);
        let pdf = |x: f64| (-0.5 * x * x).exp() / std::f64::consts::TAU.sqrt();
        let mut cdf = vec![0.0f64];
        while cdf.len() < 8001 {
            let x = lo + step * (cdf.len() - 1) as f64;
            let last = cdf[cdf.len() - 1];
            cdf.push(last + 0.5 * step * (pdf(x) + pdf(x + step)));
        }
        let mut lower_half = Vec::with_capacity(len / 2);
        let mut k = 0;
        for i in 0..len / 2 {
            let p = (i as f64 + 0.5) / len as f64;
            while cdf[k + 1] < p {
                k += 1;
            }
            let t = (p - cdf[k]) / (cdf[k + 1] - cdf[k]);
            lower_half.push(lo + step * (k as f64 + t));
        }
        // Mirrored, so the mean is exactly 0.
        let values: Vec<f64> = lower_half
            .iter()
            .copied()
            .chain(lower_half.iter().rev().map(|x| -x))
            .collect();
        let std = (values.iter().map(|x| x * x).sum::<f64>() / len as f64).sqrt();
        values.iter().map(|x| (x / std) as f32).collect()
    })
}

/// Adds sensor noise to `image` in place and clips at the full well.
///
/// Each channel of each pixel collects `e = radiance · gain · electrons_per_unit` electrons,
/// where `gain` is the fixed PRNU pattern (uniform with standard deviation `prnu`, drawn from
/// [`PRNU_PATTERN_SEED`]); the result is `e + sqrt(e + read_noise²) · n` with `n` standard
/// normal (the Gaussian approximation to Poisson shot noise plus Gaussian read
/// noise), clamped to `[0, full_well_e]`, and converted back to radiance units. Negative or
/// NaN radiance counts as 0.
///
/// Row `y` draws from `Rng::derive(seed', y)`, so the output is the same whatever the thread
/// count.
///
/// # Panics
///
/// If `image.pixels.len()` is not `width * height`.
pub fn add_noise_mut(image: &mut RadianceImage, model: &NoiseModel, seed: u64) {
    add_noise_with_gain_mut(image, model, seed, |_, gains| gains.fill(1.0));
}

/// [`add_noise_mut`] after multiplying the pixels of each row `y` by the gains that
/// `gains_in_row(y, gains)` writes: exposure and vignetting folded into the noise pass, which
/// saves [`capture`](super::capture) two passes over the image.
pub(super) fn add_noise_with_gain_mut(
    image: &mut RadianceImage,
    model: &NoiseModel,
    seed: u64,
    gains_in_row: impl Fn(usize, &mut [f32]) + Sync,
) {
    let w = image.width as usize;
    assert_eq!(
        image.pixels.len(),
        w * image.height as usize,
        "RadianceImage size mismatch"
    );
    if w == 0 {
        return;
    }
    let frame_seed = mix64(seed ^ NOISE_SEED_SALT);
    // f32 keeps 7 significant digits, far finer than the noise, and is faster than f64.
    let scale = model.electrons_per_unit() as f32;
    let per_electron = 1.0 / scale;
    let normals = normal_table();
    let full_well = model.full_well_e as f32;
    let read2 = (model.read_noise_e * model.read_noise_e) as f32;
    // A uniform on [-a, a] has standard deviation a / √3.
    let prnu_half_width = (model.prnu * 3f64.sqrt()) as f32;
    let rows = image.pixels.par_chunks_mut(w).enumerate();
    rows.for_each_init(
        || vec![0.0f32; w],
        |light_gains, (y, row)| {
            gains_in_row(y, light_gains);
            let mut rng = Rng::derive(frame_seed, y as u64);
            let mut pattern = Rng::derive(PRNU_PATTERN_SEED, y as u64);
            let mask = (1u64 << NORMAL_TABLE_BITS) - 1;
            for (p, &light_gain) in row.iter_mut().zip(light_gains.iter()) {
                let bits = rng.next_u64();
                let gains = if model.prnu > 0.0 {
                    let bits = pattern.next_u64();
                    [0, 21, 42].map(|shift| {
                        let u = ((bits >> shift) & 0x1f_ffff) as f32 * (1.0 / (1u32 << 21) as f32);
                        1.0 + prnu_half_width * (2.0 * u - 1.0)
                    })
                } else {
                    [1.0; 3]
                };
                for (c, (v, gain)) in p.iter_mut().zip(gains).enumerate() {
                    let n = normals[((bits >> (NORMAL_TABLE_BITS * c as u32)) & mask) as usize];
                    // `max` maps NaN to 0 (`clamp` would keep it); `min` keeps infinite glare
                    // finite.
                    #[expect(clippy::manual_clamp, reason = "NaN must become 0")]
                    let e = (*v * light_gain * scale * gain).max(0.0).min(1e30);
                    let noisy = e + (e + read2).sqrt() * n;
                    *v = noisy.clamp(0.0, full_well) * per_electron;
                }
            }
        },
    );
}

/// [`add_noise_mut`] on a copy.
pub fn add_noise(image: &RadianceImage, model: &NoiseModel, seed: u64) -> RadianceImage {
    let mut out = image.clone();
    add_noise_mut(&mut out, model, seed);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(value: f32) -> RadianceImage {
        let mut image = RadianceImage::new(200, 100);
        image.pixels.fill([value; 3]);
        image
    }

    fn mean_and_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
        let n = values.clone().count() as f64;
        let mean = values.clone().sum::<f64>() / n;
        let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn normal_table_is_a_standard_normal() {
        let table = normal_table();
        let n = table.len() as f64;
        let moment = |k: i32| table.iter().map(|&x| f64::from(x).powi(k)).sum::<f64>() / n;
        assert!(moment(1).abs() < 1e-6);
        assert!((moment(2) - 1.0).abs() < 1e-5);
        assert!((moment(4) - 3.0).abs() < 0.05, "kurtosis {}", moment(4));
        let beyond_2_sigma = table.iter().filter(|x| x.abs() > 2.0).count() as f64 / n;
        assert!((beyond_2_sigma - 0.0455).abs() < 0.002, "{beyond_2_sigma}");
        assert!(table.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn noise_matches_the_model() {
        let model = NoiseModel {
            full_well_e: 5000.0,
            read_noise_e: 8.0,
            prnu: 0.0,
        };
        for level in [0.02f32, 0.2, 0.9] {
            let out = add_noise(&flat(level), &model, 42);
            let (mean, std) = mean_and_std(out.pixels.iter().map(|p| f64::from(p[1])));
            let expected = model.std_dev(f64::from(level));
            assert!(
                (mean - f64::from(level)).abs() < 0.1 * expected,
                "{level} {mean}"
            );
            assert!(
                (std / expected - 1.0).abs() < 0.05,
                "{level}: {std} vs {expected}"
            );
        }
    }

    #[test]
    fn prnu_is_a_fixed_pattern() {
        let model = NoiseModel {
            full_well_e: 1e12,
            read_noise_e: 0.0,
            prnu: 0.005,
        };
        let a = add_noise(&flat(0.5), &model, 1);
        let b = add_noise(&flat(0.5), &model, 2);
        // With a huge full well, shot noise vanishes and only the pattern is left.
        for (p, q) in a.pixels.iter().zip(&b.pixels) {
            assert!((p[0] - q[0]).abs() < 1e-5);
        }
        let (_, std) = mean_and_std(a.pixels.iter().map(|p| f64::from(p[0]) / 0.5));
        assert!((std - 0.005).abs() < 0.0005, "{std}");
    }

    #[test]
    fn clips_at_full_well() {
        let model = NoiseModel {
            full_well_e: 4000.0,
            read_noise_e: 3.0,
            prnu: 0.005,
        };
        let out = add_noise(&flat(10.0), &model, 7);
        assert!(
            out.pixels
                .iter()
                .flatten()
                .all(|&v| (v - 1.25).abs() < 1e-6)
        );
        let mut odd = flat(0.5);
        odd.pixels[0] = [f32::NAN, f32::INFINITY, -1.0];
        let out = add_noise(&odd, &model, 7);
        assert!(out.pixels[0].iter().all(|v| (0.0..=1.25).contains(v)));
    }
}
