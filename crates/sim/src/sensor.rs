//! The camera: turns the optical image that reaches the sensor ([`RadianceImage`], linear
//! light) into the 8-bit picture a PTZ block camera delivers.
//!
//! [`capture`] applies, in physical order: defocus blur ([`blur_disc`]), motion blur
//! ([`blur_motion`]), vignetting ([`vignette_mut`]), exposure ([`expose_mut`]), sensor noise
//! and clipping ([`add_noise_mut`]), Bayer sampling and demosaicing ([`demosaic_bayer`]),
//! white balance and the sRGB curve ([`rgb8_from_radiance`]), sharpening ([`sharpen`]) and
//! JPEG compression ([`encode_jpeg_roundtrip`]). Each step is also usable alone.
//!
//! Image coordinates: pixel `(i, j)` covers `[i, i+1) × [j, j+1)`, x to the right, y down.
//!
//! ```
//! use gaugebot_sim::radiance::RadianceImage;
//! use gaugebot_sim::sensor::{SensorEffects, capture};
//!
//! let mut scene = RadianceImage::new(64, 48);
//! scene.pixels.fill([0.18, 0.18, 0.18]);
//! let effects = SensorEffects { defocus_radius_px: 1.5, ..SensorEffects::default() };
//! let picture = capture(&scene, &effects, 7)?;
//! assert_eq!(picture.dimensions(), (64, 48));
//! # Ok::<(), gaugebot_sim::error::SimError>(())
//! ```

mod blur;
mod illumination;
mod isp;
mod noise;

pub use blur::{Kernel, MAX_BLUR_PX, Tap, blur_disc, blur_motion, convolve, convolve_reference};
pub use illumination::{
    CORNER_ILLUMINATION_AT_FULL_STRENGTH, Vignetting, expose, expose_mut, vignette, vignette_mut,
};
pub use isp::{
    decode_jpeg, demosaic_bayer, encode_jpeg, encode_jpeg_roundtrip, rgb8_from_radiance, sharpen,
};
pub use noise::{
    NoiseModel, PRNU_PATTERN_SEED, WHITE_FRACTION_OF_FULL_WELL, add_noise, add_noise_mut,
};

use crate::error::SimError;
use crate::radiance::RadianceImage;

/// Largest exposure change [`capture`] accepts, stops.
pub const MAX_EXPOSURE_EV: f64 = 20.0;

/// What the camera does to the light, from lens to JPEG. `Default` is a clean, well-exposed
/// modern block camera: no blur, slight vignetting, small noise, Bayer demosaicing, mild
/// sharpening, JPEG at quality 92.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SensorEffects {
    /// Defocus: radius of the circle of confusion on the sensor, pixels (0 = in focus).
    pub defocus_radius_px: f64,
    /// Motion blur: length of the smear during the exposure, pixels (0 = none).
    pub motion_blur_px: f64,
    /// Direction of the motion blur in the image: 0 = along +x, positive toward +y
    /// (clockwise on screen), radians.
    pub motion_blur_dir_rad: f64,
    /// Vignetting strength: 0 = none, 1 = corners at 60 % (see [`Vignetting`]).
    pub vignetting: f64,
    /// Exposure change, stops: +1 doubles the light collected.
    pub exposure_ev: f64,
    /// Full-well capacity, electrons; radiance 1.0 fills 80 % of it, and the sensor clips
    /// at the full well (radiance 1.25 at 0 EV).
    pub full_well_e: f64,
    /// Read noise, electrons RMS.
    pub read_noise_e: f64,
    /// Fixed-pattern pixel response non-uniformity, relative standard deviation
    /// (0.005 = 0.5 %).
    pub prnu: f64,
    /// Simulate the RGGB colour-filter array and bilinear demosaicing.
    pub demosaic: bool,
    /// White-balance gains for red, green and blue, applied to linear light.
    pub white_balance: [f64; 3],
    /// Unsharp-mask amount on luma (0 = none, 0.3 = a typical ISP, 1 = strong).
    pub sharpen: f64,
    /// JPEG quality 1..=100, or `None` for the uncompressed picture.
    pub jpeg_quality: Option<u8>,
    /// Centre of the vignetting, pixels; `None` = the image centre.
    pub principal_point_px: Option<[f64; 2]>,
}

impl Default for SensorEffects {
    fn default() -> SensorEffects {
        SensorEffects {
            defocus_radius_px: 0.0,
            motion_blur_px: 0.0,
            motion_blur_dir_rad: 0.0,
            vignetting: 0.1,
            exposure_ev: 0.0,
            // A 1/2.8" sensor with 2.9 µm pixels.
            full_well_e: 10_000.0,
            read_noise_e: 2.5,
            prnu: 0.005,
            demosaic: true,
            white_balance: [1.0, 1.0, 1.0],
            sharpen: 0.3,
            jpeg_quality: Some(92),
            principal_point_px: None,
        }
    }
}

impl SensorEffects {
    /// The sensor's noise parameters.
    pub fn noise_model(&self) -> NoiseModel {
        NoiseModel {
            full_well_e: self.full_well_e,
            read_noise_e: self.read_noise_e,
            prnu: self.prnu,
        }
    }

    /// Checks every field's range.
    ///
    /// # Errors
    ///
    /// [`SimError::InvalidEffects`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SimError> {
        fn check(ok: bool, field: &str, message: &str) -> Result<(), SimError> {
            if ok {
                Ok(())
            } else {
                Err(SimError::InvalidEffects {
                    field: field.to_owned(),
                    message: message.to_owned(),
                })
            }
        }
        let blur_range = "must be in 0 ..= 64 px";
        check(
            (0.0..=MAX_BLUR_PX).contains(&self.defocus_radius_px),
            "defocus_radius_px",
            blur_range,
        )?;
        check(
            (0.0..=MAX_BLUR_PX).contains(&self.motion_blur_px),
            "motion_blur_px",
            blur_range,
        )?;
        check(
            self.motion_blur_dir_rad.is_finite(),
            "motion_blur_dir_rad",
            "must be finite",
        )?;
        check(
            self.vignetting.is_finite() && self.vignetting >= 0.0,
            "vignetting",
            "must be finite and not negative",
        )?;
        check(
            self.exposure_ev.abs() <= MAX_EXPOSURE_EV,
            "exposure_ev",
            "must be in -20 ..= 20 stops",
        )?;
        check(
            self.full_well_e.is_finite() && self.full_well_e > 0.0,
            "full_well_e",
            "must be finite and positive",
        )?;
        check(
            self.read_noise_e.is_finite() && self.read_noise_e >= 0.0,
            "read_noise_e",
            "must be finite and not negative",
        )?;
        check(
            (0.0..=0.5).contains(&self.prnu),
            "prnu",
            "must be in 0 ..= 0.5",
        )?;
        check(
            self.white_balance
                .iter()
                .all(|g| g.is_finite() && *g >= 0.0),
            "white_balance",
            "gains must be finite and not negative",
        )?;
        check(
            self.sharpen.is_finite() && self.sharpen >= 0.0,
            "sharpen",
            "must be finite and not negative",
        )?;
        check(
            self.jpeg_quality.is_none_or(|q| (1..=100).contains(&q)),
            "jpeg_quality",
            "must be in 1 ..= 100",
        )?;
        check(
            self.principal_point_px
                .is_none_or(|p| p.iter().all(|v| v.is_finite())),
            "principal_point_px",
            "must be finite",
        )
    }
}

/// Takes the picture: applies every effect of `effects` to `radiance`, in physical order
/// (see the module documentation). `seed` drives the noise; the output is byte-identical
/// for the same inputs whatever the rayon thread count.
///
/// # Errors
///
/// [`SimError::SizeMismatch`] if the radiance buffer does not match its size,
/// [`SimError::InvalidEffects`] if a parameter is out of range, [`SimError::Encode`] if the
/// JPEG round trip fails (e.g. an empty image or a side above 65535 px).
pub fn capture(
    radiance: &RadianceImage,
    effects: &SensorEffects,
    seed: u64,
) -> Result<image::RgbImage, SimError> {
    let expected = radiance.width as usize * radiance.height as usize;
    if radiance.pixels.len() != expected {
        return Err(SimError::SizeMismatch {
            expected,
            got: radiance.pixels.len(),
        });
    }
    effects.validate()?;
    let mut light = blur_disc(radiance, effects.defocus_radius_px);
    let motion = Kernel::line(effects.motion_blur_px, effects.motion_blur_dir_rad);
    if !motion.is_identity() {
        light = convolve(&light, &motion);
    }
    // Vignetting and exposure, folded into the noise pass (same as `vignette_mut` then
    // `expose_mut` then `add_noise_mut`, up to float rounding).
    let vignetting = Vignetting::new(
        radiance.width,
        radiance.height,
        effects.vignetting,
        effects.principal_point_px,
    );
    let exposure = effects.exposure_ev.exp2() as f32;
    noise::add_noise_with_gain_mut(&mut light, &effects.noise_model(), seed, |y, gains| {
        vignetting.factors_in_row(y, gains);
        for g in gains.iter_mut() {
            *g *= exposure;
        }
    });
    if effects.demosaic {
        light = demosaic_bayer(&light);
    }
    let picture = sharpen(
        &rgb8_from_radiance(&light, effects.white_balance),
        effects.sharpen,
    );
    match effects.jpeg_quality {
        Some(quality) => encode_jpeg_roundtrip(&picture, quality),
        None => Ok(picture),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radiance::srgb_from_linear;
    use crate::rng::Rng;

    /// A scene with edges, colour gradients and a glare spot.
    fn scene(width: u32, height: u32) -> RadianceImage {
        let mut rng = Rng::new(99);
        let mut image = RadianceImage::new(width, height);
        for y in 0..height {
            for x in 0..width {
                let base = if (x / 16 + y / 16) % 2 == 0 {
                    0.7
                } else {
                    0.05
                };
                let glare = if x.abs_diff(width / 2) < 4 && y.abs_diff(height / 2) < 4 {
                    8.0
                } else {
                    0.0
                };
                let jitter = 0.02 * rng.unit() as f32;
                let (u, v) = (x as f32 / width as f32, y as f32 / height as f32);
                *image.get_mut(x, y) = [
                    base + glare + jitter + 0.2 * u,
                    base * 0.8 + glare + 0.2 * v,
                    base * 0.5 + glare + 0.3 * u * v,
                ];
            }
        }
        image
    }

    fn flat(value: f32) -> RadianceImage {
        let mut image = RadianceImage::new(128, 96);
        image.pixels.fill([value; 3]);
        image
    }

    /// Only the noise and the tone curve.
    fn noise_only() -> SensorEffects {
        SensorEffects {
            vignetting: 0.0,
            prnu: 0.0,
            demosaic: false,
            sharpen: 0.0,
            jpeg_quality: None,
            ..SensorEffects::default()
        }
    }

    fn noiseless() -> SensorEffects {
        SensorEffects {
            full_well_e: 1e12,
            read_noise_e: 0.0,
            ..noise_only()
        }
    }

    fn channel_stats(image: &image::RgbImage, c: usize) -> (f64, f64) {
        let n = f64::from(image.width() * image.height());
        let mean = image.pixels().map(|p| f64::from(p[c])).sum::<f64>() / n;
        let var = image
            .pixels()
            .map(|p| (f64::from(p[c]) - mean).powi(2))
            .sum::<f64>()
            / (n - 1.0);
        (mean, var.sqrt())
    }

    #[test]
    fn same_seed_gives_the_same_bytes_on_any_thread_count() {
        let radiance = scene(96, 64);
        let effects = SensorEffects {
            defocus_radius_px: 1.3,
            motion_blur_px: 2.5,
            motion_blur_dir_rad: 0.3,
            vignetting: 0.5,
            ..SensorEffects::default()
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool")
                .install(|| capture(&radiance, &effects, 1234))
                .expect("captures")
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(1));
        let other = capture(&radiance, &effects, 1235).expect("captures");
        assert_ne!(one, other);
    }

    #[test]
    fn noise_std_matches_the_model() {
        let effects = SensorEffects {
            full_well_e: 2000.0,
            read_noise_e: 5.0,
            ..noise_only()
        };
        let level = 0.2;
        let out = capture(&flat(level as f32), &effects, 5).expect("captures");
        // The model's linear-light sigma through the slope of the sRGB curve, plus the
        // quantisation's 1/12 level².
        let sigma = effects.noise_model().std_dev(level);
        let slope = f64::from(
            srgb_from_linear((level + 1e-3) as f32) - srgb_from_linear((level - 1e-3) as f32),
        ) / 2e-3
            * 255.0;
        let expected = ((sigma * slope).powi(2) + 1.0 / 12.0).sqrt();
        for c in 0..3 {
            let (mean, std) = channel_stats(&out, c);
            let grey = f64::from(srgb_from_linear(level as f32)) * 255.0;
            assert!((mean - grey).abs() < 0.5, "{mean} vs {grey}");
            assert!((std / expected - 1.0).abs() < 0.3, "{std} vs {expected}");
        }
    }

    #[test]
    fn one_stop_doubles_linear_radiance() {
        let tone = |v: f32| (srgb_from_linear(v) * 255.0).round() as u8;
        let brighter = SensorEffects {
            exposure_ev: 1.0,
            ..noiseless()
        };
        let out = capture(&flat(0.2), &brighter, 1).expect("captures");
        assert!(out.pixels().all(|p| p.0 == [tone(0.4); 3]));
        // 0.8 doubled is past the full well: clipped white.
        let out = capture(&flat(0.8), &brighter, 1).expect("captures");
        assert!(out.pixels().all(|p| p.0 == [255; 3]));
    }

    #[test]
    fn glare_saturates() {
        let out = capture(&flat(50.0), &SensorEffects::default(), 3).expect("captures");
        assert!(out.pixels().all(|p| p.0.iter().all(|&v| v >= 254)));
    }

    #[test]
    fn jpeg_changes_pixels_but_keeps_the_mean() {
        let radiance = scene(64, 64);
        let raw = capture(&radiance, &noise_only(), 8).expect("captures");
        let effects = SensorEffects {
            jpeg_quality: Some(30),
            ..noise_only()
        };
        let compressed = capture(&radiance, &effects, 8).expect("captures");
        assert_ne!(raw, compressed);
        for c in 0..3 {
            let (a, b) = (channel_stats(&raw, c).0, channel_stats(&compressed, c).0);
            assert!((a - b).abs() < 1.0, "{a} vs {b}");
        }
    }

    #[test]
    fn default_effects_are_valid_and_serialise() {
        let effects = SensorEffects::default();
        effects.validate().expect("valid");
        let json = serde_json::to_string(&effects).expect("serialises");
        let back: SensorEffects = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, effects);
        let partial: SensorEffects =
            serde_json::from_str(r#"{"defocus_radius_px": 2.0}"#).expect("parses");
        assert_eq!(partial.defocus_radius_px, 2.0);
        assert_eq!(partial.jpeg_quality, Some(92));
    }

    #[test]
    fn bad_input_is_an_error() {
        let radiance = flat(0.5);
        let bad = [
            SensorEffects {
                full_well_e: 0.0,
                ..SensorEffects::default()
            },
            SensorEffects {
                defocus_radius_px: f64::NAN,
                ..SensorEffects::default()
            },
            SensorEffects {
                jpeg_quality: Some(0),
                ..SensorEffects::default()
            },
        ];
        for effects in &bad {
            assert!(matches!(
                capture(&radiance, effects, 0),
                Err(SimError::InvalidEffects { .. })
            ));
        }
        let mut broken = radiance.clone();
        broken.pixels.pop();
        assert!(matches!(
            capture(&broken, &SensorEffects::default(), 0),
            Err(SimError::SizeMismatch { .. })
        ));
        assert!(matches!(
            capture(&RadianceImage::new(0, 0), &SensorEffects::default(), 0),
            Err(SimError::Encode { .. })
        ));
        let empty = SensorEffects {
            jpeg_quality: None,
            ..SensorEffects::default()
        };
        assert_eq!(
            capture(&RadianceImage::new(0, 0), &empty, 0)
                .expect("empty")
                .dimensions(),
            (0, 0)
        );
    }

    /// Timing of a 768 × 432 frame; run with
    /// `cargo test --release -p gaugebot-sim capture_speed -- --ignored --nocapture`.
    #[test]
    #[ignore = "timing, run in release"]
    fn capture_speed() {
        let radiance = scene(768, 432);
        let effects = SensorEffects {
            defocus_radius_px: 3.0,
            motion_blur_px: 2.0,
            vignetting: 0.3,
            ..SensorEffects::default()
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let n = 20;
            // The fastest of n runs: the machine is shared, and the minimum is the cost.
            let time_ms = |f: &mut dyn FnMut()| {
                (0..n)
                    .map(|_| {
                        let start = std::time::Instant::now();
                        f();
                        start.elapsed().as_secs_f64() * 1e3
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            let mut seed = 0;
            let ms = time_ms(&mut || {
                seed += 1;
                capture(&radiance, &effects, seed).expect("captures");
            });
            let blurred = blur_disc(&radiance, 3.0);
            let noisy = add_noise(&blurred, &effects.noise_model(), 1);
            let mosaic = demosaic_bayer(&noisy);
            let rgb = rgb8_from_radiance(&mosaic, [1.0; 3]);
            let jpeg = encode_jpeg(&rgb, 92).expect("encodes");
            let stages = [
                ("disc", time_ms(&mut || drop(blur_disc(&radiance, 3.0)))),
                (
                    "motion",
                    time_ms(&mut || drop(blur_motion(&radiance, 2.0, 0.0))),
                ),
                (
                    "vignette",
                    time_ms(&mut || drop(vignette(&radiance, 0.3, None))),
                ),
                (
                    "noise",
                    time_ms(&mut || drop(add_noise(&blurred, &effects.noise_model(), 1))),
                ),
                ("demosaic", time_ms(&mut || drop(demosaic_bayer(&noisy)))),
                (
                    "tone",
                    time_ms(&mut || drop(rgb8_from_radiance(&mosaic, [1.0; 3]))),
                ),
                ("sharpen", time_ms(&mut || drop(sharpen(&rgb, 0.3)))),
                ("jpeg encode", time_ms(&mut || drop(encode_jpeg(&rgb, 92)))),
                ("jpeg decode", time_ms(&mut || drop(decode_jpeg(&jpeg)))),
            ];
            let breakdown: Vec<String> =
                stages.iter().map(|(s, t)| format!("{s} {t:.2}")).collect();
            println!("capture {ms:.1} ms: {}", breakdown.join(", "));
            assert!(ms < 30.0, "{ms} ms");
        });
    }
}
