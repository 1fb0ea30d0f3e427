//! The zoom lens and sensor of a PTZ block camera.

use serde::{Deserialize, Serialize};

use crate::camera::{PinholeCamera, RadialDistortion};

/// A PTZ block camera's zoom lens and sensor.
///
/// [`Default`] is like a Sony FCB-EV7520 (20× optical zoom): focal length 4.3 mm to 86 mm,
/// a 1920 × 1080 sensor with 2.9 µm pixels, barrel distortion `k1 = -0.06` at the wide end
/// fading to 0 at the tele end, principal point at the image centre. Its horizontal field of
/// view at the wide end is about 66° (paraxial; 67° with the barrel distortion).
///
/// The output image may be smaller than the sensor (the robot streams 768 × 432): it is
/// taken to show the whole sensor width, scaled uniformly, so the effective pixel pitch is
/// `pixel_pitch_um * sensor_width_px / width_px`.
///
/// ```
/// use gaugebot_geometry::ZoomLens;
///
/// let lens = ZoomLens::default();
/// assert_eq!(lens.max_zoom(), 20.0);
/// let wide = lens.camera(1.0, 768, 432);
/// let fov_deg = wide.horizontal_fov_rad().to_degrees();
/// assert!((60.0..68.0).contains(&fov_deg));
/// let tele = lens.camera(20.0, 768, 432);
/// assert!((tele.focal_length_px / wide.focal_length_px - 20.0).abs() < 1e-9);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ZoomLens {
    /// Focal length at the wide end (zoom 1), millimetres.
    pub focal_min_mm: f64,
    /// Focal length at the tele end, millimetres.
    pub focal_max_mm: f64,
    /// Sensor width in pixels.
    pub sensor_width_px: u32,
    /// Sensor height in pixels.
    pub sensor_height_px: u32,
    /// Sensor pixel pitch, micrometres (square pixels).
    pub pixel_pitch_um: f64,
    /// Radial distortion `k1` at the wide end (negative: barrel).
    pub k1_wide: f64,
    /// Radial distortion `k1` at the tele end.
    pub k1_tele: f64,
    /// Principal point offset from the image centre `[x, y]`, in *sensor* pixels; scaled
    /// with the image like the pitch.
    pub principal_offset_px: [f64; 2],
}

impl Default for ZoomLens {
    fn default() -> Self {
        ZoomLens {
            focal_min_mm: 4.3,
            focal_max_mm: 86.0,
            sensor_width_px: 1920,
            sensor_height_px: 1080,
            pixel_pitch_um: 2.9,
            k1_wide: -0.06,
            k1_tele: 0.0,
            principal_offset_px: [0.0, 0.0],
        }
    }
}

impl ZoomLens {
    /// The focal length in millimetres at a zoom factor: `focal_min_mm * zoom`, clamped to
    /// `[focal_min_mm, focal_max_mm]` (zoom 1 is the wide end).
    pub fn focal_length_mm(&self, zoom: f64) -> f64 {
        (self.focal_min_mm * zoom).clamp(self.focal_min_mm, self.focal_max_mm)
    }

    /// The largest useful zoom factor, `focal_max_mm / focal_min_mm`.
    pub fn max_zoom(&self) -> f64 {
        self.focal_max_mm / self.focal_min_mm
    }

    /// The lens distortion at a zoom factor: `k1` goes from `k1_wide` to `k1_tele`
    /// linearly in the logarithm of the focal length (so most of the change happens in the
    /// first few steps of zoom, as in real zoom lenses); `k2 = 0`.
    pub fn distortion(&self, zoom: f64) -> RadialDistortion {
        let span = (self.focal_max_mm / self.focal_min_mm).ln();
        let t = if span > 0.0 {
            (self.focal_length_mm(zoom) / self.focal_min_mm).ln() / span
        } else {
            0.0
        };
        RadialDistortion {
            k1: self.k1_wide + (self.k1_tele - self.k1_wide) * t,
            k2: 0.0,
        }
    }

    /// The pinhole camera seen in a `width_px × height_px` output image at a zoom factor.
    ///
    /// The output shows the whole sensor width (see the type docs); the principal point is
    /// the image centre plus the scaled [`principal_offset_px`](Self::principal_offset_px).
    pub fn camera(&self, zoom: f64, width_px: u32, height_px: u32) -> PinholeCamera {
        let output_from_sensor = f64::from(width_px) / f64::from(self.sensor_width_px);
        let pitch_um = self.pixel_pitch_um / output_from_sensor;
        let focal_length_px = self.focal_length_mm(zoom) * 1000.0 / pitch_um;
        PinholeCamera {
            width_px,
            height_px,
            focal_length_px,
            principal_point_px: [
                f64::from(width_px) / 2.0 + self.principal_offset_px[0] * output_from_sensor,
                f64::from(height_px) / 2.0 + self.principal_offset_px[1] * output_from_sensor,
            ],
            distortion: self.distortion(zoom),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn focal_length_is_clamped() {
        let lens = ZoomLens::default();
        assert_eq!(lens.focal_length_mm(1.0), 4.3);
        assert_eq!(lens.focal_length_mm(0.5), 4.3);
        assert!((lens.focal_length_mm(10.0) - 43.0).abs() < 1e-12);
        assert_eq!(lens.focal_length_mm(25.0), 86.0);
        assert!((lens.max_zoom() - 20.0).abs() < 1e-12);
    }

    #[test]
    fn default_wide_fov_matches_the_block_camera() {
        let camera = ZoomLens::default().camera(1.0, 768, 432);
        // Effective pitch 2.9 µm * 1920 / 768 = 7.25 µm, so f = 4.3 mm / 7.25 µm.
        assert!((camera.focal_length_px - 4300.0 / 7.25).abs() < 1e-9);
        let paraxial_deg = camera.paraxial_horizontal_fov_rad().to_degrees();
        assert!((60.0..66.0).contains(&paraxial_deg), "{paraxial_deg}");
        // Barrel distortion at the wide end adds a little over a degree.
        let fov_deg = camera.horizontal_fov_rad().to_degrees();
        assert!(
            (paraxial_deg..paraxial_deg + 2.0).contains(&fov_deg),
            "{fov_deg}"
        );
        assert_eq!(camera.principal_point_px, [384.0, 216.0]);
    }

    #[test]
    fn tele_fov_is_narrow() {
        let camera = ZoomLens::default().camera(20.0, 768, 432);
        let fov_deg = camera.horizontal_fov_rad().to_degrees();
        assert!((3.0..4.0).contains(&fov_deg), "{fov_deg}");
    }

    #[test]
    fn output_size_scales_focal_length_not_fov() {
        let lens = ZoomLens::default();
        let small = lens.camera(3.0, 768, 432);
        let full = lens.camera(3.0, 1920, 1080);
        assert!((small.horizontal_fov_rad() - full.horizontal_fov_rad()).abs() < 1e-12);
        assert!((full.focal_length_px / small.focal_length_px - 2.5).abs() < 1e-12);
    }

    #[test]
    fn distortion_fades_with_zoom() {
        let lens = ZoomLens::default();
        assert_eq!(lens.distortion(1.0).k1, -0.06);
        assert!(lens.distortion(20.0).k1.abs() < 1e-15);
        let mut previous = lens.distortion(1.0).k1;
        for zoom in [2.0, 4.0, 8.0, 16.0] {
            let k1 = lens.distortion(zoom).k1;
            assert!(k1 > previous && k1 < 0.0);
            previous = k1;
        }
    }

    #[test]
    fn principal_offset_scales_with_image() {
        let lens = ZoomLens {
            principal_offset_px: [10.0, -5.0],
            ..ZoomLens::default()
        };
        let camera = lens.camera(1.0, 768, 432);
        assert!((camera.principal_point_px[0] - 388.0).abs() < 1e-12);
        assert!((camera.principal_point_px[1] - 214.0).abs() < 1e-12);
    }
}
