//! Light in the scene: the paper's four lighting scenes (indoor, outdoor at 9:00, 12:00
//! and 16:00) as a key light, a sky or room fill, and a reflected environment for glass.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// The lighting scenes of the seed paper's Table VII.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LightingScene {
    /// Indoor: ceiling lamps, soft shadows.
    Indoor,
    /// Outdoor, low morning sun from the left.
    Morning,
    /// Outdoor, high midday sun, hard shadows and glare.
    Noon,
    /// Outdoor, low warm afternoon sun from the right.
    Afternoon,
}

impl LightingScene {
    /// All four, in the paper's order.
    pub const ALL: [LightingScene; 4] = [
        LightingScene::Indoor,
        LightingScene::Morning,
        LightingScene::Noon,
        LightingScene::Afternoon,
    ];

    /// Lower-case name, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            LightingScene::Indoor => "indoor",
            LightingScene::Morning => "morning",
            LightingScene::Noon => "noon",
            LightingScene::Afternoon => "afternoon",
        }
    }

    /// Parses a name given by [`LightingScene::name`].
    pub fn from_name(name: &str) -> Option<LightingScene> {
        LightingScene::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Light falling on the scene. Radiances are linear RGB where 1.0 is the level a white
/// diffuse surface facing the key light reaches at nominal exposure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Which scene this was drawn from.
    pub scene: LightingScene,
    /// Unit vector from the scene toward the key light (sun or lamp), world frame.
    pub key_direction: [f64; 3],
    /// Key light colour times intensity.
    pub key_rgb: [f64; 3],
    /// Angular radius of the key light, radians: sets the softness of shadows and the size of
    /// the glare spot on cover glass.
    pub key_radius_rad: f64,
    /// Uniform fill light (sky or room bounce) colour times intensity.
    pub fill_rgb: [f64; 3],
    /// Brightness of the environment reflected in cover glass, above the horizon.
    pub sky_rgb: [f64; 3],
    /// Brightness of the environment reflected in cover glass, below the horizon.
    pub ground_rgb: [f64; 3],
    /// Radiance of the key light's own image in glass (glare), relative to white.
    pub glare_gain: f64,
    /// Correlated colour temperature of the key light, kelvin.
    pub key_temperature_k: f64,
}

impl Lighting {
    /// A random lighting of the given scene, facing a wall whose outward normal is roughly
    /// world -Y.
    pub fn random(scene: LightingScene, rng: &mut Rng) -> Lighting {
        let deg = f64::to_radians;
        // Azimuth measured from -Y (straight out of the wall toward the robot), positive
        // toward +X; elevation above the horizon.
        let (azimuth, elevation, temp_k, key, fill, radius, glare) = match scene {
            // Ceiling lamps: broad sources, much of the light arriving diffusely.
            LightingScene::Indoor => (
                rng.range(-30.0, 30.0),
                rng.range(25.0, 55.0),
                rng.range(3800.0, 5200.0),
                rng.range(0.35, 0.6),
                rng.range(0.5, 0.7),
                deg(rng.range(15.0, 30.0)),
                rng.range(1.0, 2.5),
            ),
            LightingScene::Morning => (
                rng.range(-75.0, -35.0),
                rng.range(15.0, 35.0),
                rng.range(4300.0, 5200.0),
                rng.range(0.8, 1.0),
                rng.range(0.25, 0.35),
                deg(0.27),
                rng.range(15.0, 40.0),
            ),
            LightingScene::Noon => (
                rng.range(-30.0, 30.0),
                rng.range(55.0, 75.0),
                rng.range(5300.0, 6200.0),
                rng.range(0.9, 1.1),
                rng.range(0.3, 0.45),
                deg(0.27),
                rng.range(25.0, 60.0),
            ),
            LightingScene::Afternoon => (
                rng.range(35.0, 75.0),
                rng.range(12.0, 32.0),
                rng.range(3500.0, 4500.0),
                rng.range(0.75, 0.95),
                rng.range(0.22, 0.32),
                deg(0.27),
                rng.range(15.0, 40.0),
            ),
        };
        let (az, el) = (deg(azimuth), deg(elevation));
        let dir = Vector3::new(az.sin() * el.cos(), -az.cos() * el.cos(), el.sin());
        let key_color = rgb_from_temperature(temp_k);
        let (fill_color, sky, ground) = match scene {
            LightingScene::Indoor => {
                let c = rgb_from_temperature(temp_k + rng.range(-300.0, 300.0));
                (
                    c,
                    scale(c, rng.range(0.5, 0.9)),
                    scale(c, rng.range(0.15, 0.3)),
                )
            }
            _ => {
                let sky = rgb_from_temperature(rng.range(8000.0, 12000.0));
                (sky, scale(sky, rng.range(0.9, 1.4)), [0.18, 0.17, 0.15])
            }
        };
        Lighting {
            scene,
            key_direction: [dir.x, dir.y, dir.z],
            key_rgb: scale(key_color, key),
            key_radius_rad: radius,
            fill_rgb: scale(fill_color, fill),
            sky_rgb: sky,
            ground_rgb: ground,
            glare_gain: glare,
            key_temperature_k: temp_k,
        }
    }

    /// The key light direction as a vector.
    pub fn key_dir(&self) -> Vector3<f64> {
        Vector3::from(self.key_direction)
    }
}

fn scale(c: [f64; 3], k: f64) -> [f64; 3] {
    c.map(|v| v * k)
}

/// Linear RGB of a black body at `kelvin`, normalised so that the green channel is 1.
/// (Fit after T. Helland's table, converted to linear light; accurate to a few per cent
/// between 2000 K and 12000 K, which is all a white-balance model needs.)
pub fn rgb_from_temperature(kelvin: f64) -> [f64; 3] {
    let t = kelvin.clamp(1500.0, 15000.0) / 100.0;
    let r = if t <= 66.0 {
        255.0
    } else {
        329.698_727_446 * (t - 60.0).powf(-0.133_204_759_2)
    };
    let g = if t <= 66.0 {
        99.470_802_586_1 * t.ln() - 161.119_568_166_1
    } else {
        288.122_169_528_3 * (t - 60.0).powf(-0.075_514_849_2)
    };
    let b = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        138.517_731_223_1 * (t - 10.0).ln() - 305.044_792_730_7
    };
    let lin =
        |v: f64| crate::radiance::linear_from_srgb((v.clamp(0.0, 255.0) / 255.0) as f32) as f64;
    let (r, g, b) = (lin(r), lin(g), lin(b));
    [r / g, 1.0, b / g]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warm_light_is_red_and_cool_light_is_blue() {
        let warm = rgb_from_temperature(3000.0);
        let cool = rgb_from_temperature(10000.0);
        assert!(warm[0] > 1.0 && warm[2] < 1.0, "{warm:?}");
        assert!(cool[0] < 1.0 && cool[2] > 1.0, "{cool:?}");
        let d65 = rgb_from_temperature(6500.0);
        assert!(d65.iter().all(|c| (c - 1.0).abs() < 0.1), "{d65:?}");
    }

    #[test]
    fn suns_sit_where_the_scene_says() {
        let mut rng = Rng::new(3);
        for _ in 0..20 {
            let morning = Lighting::random(LightingScene::Morning, &mut rng).key_dir();
            let afternoon = Lighting::random(LightingScene::Afternoon, &mut rng).key_dir();
            let noon = Lighting::random(LightingScene::Noon, &mut rng).key_dir();
            assert!(morning.x < 0.0 && afternoon.x > 0.0);
            assert!(noon.z > morning.z.max(afternoon.z));
            assert!((morning.norm() - 1.0).abs() < 1e-12);
        }
    }
}
