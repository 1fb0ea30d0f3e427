//! What a reading is: a value with its uncertainty and status, or an honest "unread" with
//! the reason, plus the evidence a person needs to check it.

use serde::{Serialize, Serializer};

/// How far a reading can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// Read, with an uncertainty within the acceptable bound.
    Ok,
    /// A value was found but something casts doubt on it (see `reason`).
    Uncertain,
    /// No value: the gauge could not be read (see `reason`).
    Unread,
}

/// Elapsed time per stage, in the order the stages ran, milliseconds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timings(pub Vec<(String, f64)>);

impl Timings {
    /// Adds a stage's time.
    pub fn push(&mut self, stage: &str, ms: f64) {
        self.0.push((stage.to_string(), ms));
    }

    /// Adds `ms` to a stage's time, the stage appended if it has none yet.
    pub fn add(&mut self, stage: &str, ms: f64) {
        match self.0.iter_mut().find(|(s, _)| s == stage) {
            Some((_, total)) => *total += ms,
            None => self.push(stage, ms),
        }
    }

    /// Sum of all stages, milliseconds.
    pub fn total_ms(&self) -> f64 {
        self.0.iter().map(|(_, ms)| ms).sum()
    }

    /// The time of one stage.
    pub fn get(&self, stage: &str) -> Option<f64> {
        self.0.iter().find(|(s, _)| s == stage).map(|(_, ms)| *ms)
    }
}

impl Serialize for Timings {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(self.0.len() + 1))?;
        for (stage, ms) in &self.0 {
            map.serialize_entry(stage, &round3(*ms))?;
        }
        map.serialize_entry("total", &round3(self.total_ms()))?;
        map.end()
    }
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Evidence behind a reading, for annotation and diagnosis.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Evidence {
    /// Dial circle found: centre and radius, pixels.
    pub dial_circle_px: Option<[f64; 3]>,
    /// Centre of the printed ring of ticks and numerals, pixels, when the pivot was taken
    /// from it (dials read without a template).
    pub ring_center_px: Option<[f64; 2]>,
    /// Centre of the pointer's hub, pixels, when the pointer was found turning about it
    /// rather than about the rim's (or ring's) centre (dials read without a template).
    pub hub_center_px: Option<[f64; 2]>,
    /// Template match score (zero-mean NCC) and scale, when a template was used.
    pub template_score: Option<f64>,
    /// Feature matches and RANSAC inliers of the homography, when one was estimated.
    pub homography_inliers: Option<[usize; 2]>,
    /// RMS reprojection error of the homography's inliers, template pixels.
    pub homography_rms_px: Option<f64>,
    /// Iterations of the photometric refinement of the homography, when it succeeded.
    pub align_iterations: Option<usize>,
    /// Standard deviation of the dial's rotation left by the photometric refinement,
    /// degrees.
    pub align_rotation_sigma_deg: Option<f64>,
    /// Homography from front-view face millimetres (x right, y down from the pivot) to
    /// image pixels, rows.
    pub image_from_face_mm: Option<[[f64; 3]; 3]>,
    /// Pointer score (share of its length that looks like pointer) of the best and the
    /// second-best candidates.
    pub pointer_scores: Option<[f64; 2]>,
    /// Ticks detected, and matched to the scale near the pointer.
    pub ticks: Option<[usize; 2]>,
    /// How the dial was put into its front view.
    pub method: Option<&'static str>,
    /// The region of the image the dial was read in, `[x, y, width, height]` pixels, when it
    /// was located in a wider view first ([`crate::locate`]).
    pub located_px: Option<[u32; 4]>,
    /// Which of the circles tried as the dial's rim gave the reading (1: the best-supported),
    /// when several may be tried (narrow pointers read without a template).
    pub dial_hypothesis: Option<usize>,
    /// How far the printed scale is turned clockwise of the spec's, degrees, when its
    /// ticks gave the turn (dials read without a template).
    pub scale_roll_deg: Option<f64>,
}

/// A reading of one gauge in one image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reading {
    /// Trust.
    pub status: Status,
    /// The value in the gauge's unit; `None` when unread.
    pub value: Option<f64>,
    /// The gauge's unit.
    pub unit: String,
    /// One standard deviation of the value, in the gauge's unit.
    pub uncertainty: Option<f64>,
    /// Why the reading is not `ok`; `None` when it is.
    pub reason: Option<String>,
    /// Pointer angle on the dial, degrees clockwise from 12 o'clock.
    pub pointer_angle_deg: Option<f64>,
    /// Image position of the pointer's pivot, pixels.
    pub center_px: Option<[f64; 2]>,
    /// Time per stage, milliseconds, with the total.
    pub timings_ms: Timings,
    /// What the reading rests on.
    pub evidence: Evidence,
}

impl Reading {
    /// The same reading with its pixel positions carried from a crop's pixels to those of
    /// the image it was cut from at `offset_px` and then scaled by `scale` (crop pixels per
    /// image pixel).
    pub fn from_crop(mut self, offset_px: [f64; 2], scale: f64) -> Reading {
        let [dx, dy] = offset_px;
        let k = 1.0 / scale;
        let point = |c: &mut [f64; 2]| {
            c[0] = c[0] * k + dx;
            c[1] = c[1] * k + dy;
        };
        if let Some(c) = self.center_px.as_mut() {
            point(c);
        }
        let ev = &mut self.evidence;
        if let Some(c) = ev.dial_circle_px.as_mut() {
            let mut p = [c[0], c[1]];
            point(&mut p);
            *c = [p[0], p[1], c[2] * k];
        }
        if let Some(c) = ev.ring_center_px.as_mut() {
            point(c);
        }
        if let Some(c) = ev.hub_center_px.as_mut() {
            point(c);
        }
        if let Some(m) = ev.image_from_face_mm.as_mut() {
            // image = T(offset) S(1 / scale) crop: rows 0 and 1 scaled, then each gains its
            // offset times row 2.
            let last = m[2];
            for (row, d) in [(0, dx), (1, dy)] {
                for (v, l) in m[row].iter_mut().zip(last) {
                    *v = *v * k + d * l;
                }
            }
        }
        self
    }

    /// An unread result with its reason.
    pub fn unread(
        unit: &str,
        reason: impl Into<String>,
        timings_ms: Timings,
        evidence: Evidence,
    ) -> Reading {
        Reading {
            status: Status::Unread,
            value: None,
            unit: unit.to_string(),
            uncertainty: None,
            reason: Some(reason.into()),
            pointer_angle_deg: None,
            center_px: None,
            timings_ms,
            evidence,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gaugebot_geometry::Homography;

    #[test]
    fn a_crops_reading_moves_into_the_frames_pixels() {
        let map = Homography::from_rows([[2.0, 0.1, 50.0], [0.0, 2.0, 40.0], [0.0, 0.0, 1.0]]);
        let evidence = Evidence {
            dial_circle_px: Some([50.0, 40.0, 30.0]),
            ring_center_px: Some([51.0, 41.0]),
            image_from_face_mm: Some(map.to_rows()),
            ..Evidence::default()
        };
        let mut r = Reading::unread("bar", "test", Timings::default(), evidence);
        r.center_px = Some([50.0, 40.0]);
        let moved = r.from_crop([100.0, 7.0], 1.0);
        assert_eq!(moved.center_px, Some([150.0, 47.0]));
        assert_eq!(moved.evidence.dial_circle_px, Some([150.0, 47.0, 30.0]));
        assert_eq!(moved.evidence.ring_center_px, Some([151.0, 48.0]));
        let h = Homography::from_rows(moved.evidence.image_from_face_mm.unwrap());
        let p = h.apply([3.0, -2.0]).unwrap();
        let q = map.apply([3.0, -2.0]).unwrap();
        assert!((p[0] - q[0] - 100.0).abs() < 1e-9 && (p[1] - q[1] - 7.0).abs() < 1e-9);
        // A crop enlarged twice: positions halve before the offset.
        let mut r = Reading::unread("bar", "test", Timings::default(), moved.evidence.clone());
        r.center_px = Some([50.0, 40.0]);
        let half = r.from_crop([10.0, 0.0], 2.0);
        assert_eq!(half.center_px, Some([35.0, 20.0]));
        assert_eq!(half.evidence.dial_circle_px, Some([85.0, 23.5, 15.0]));
        let h2 = Homography::from_rows(half.evidence.image_from_face_mm.unwrap());
        let p2 = h2.apply([3.0, -2.0]).unwrap();
        assert!((p2[0] - (p[0] / 2.0 + 10.0)).abs() < 1e-9 && (p2[1] - p[1] / 2.0).abs() < 1e-9);
    }
}
