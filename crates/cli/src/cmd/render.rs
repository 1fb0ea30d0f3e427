//! `gaugebot render face` and `gaugebot render scene`.

use gaugebot_gauge::face::{TemplateKind, render_face, render_template};
use gaugebot_sim::{GaugeChoice, LightingScene, Occlusion, RenderOptions, SceneRequest, View};

use crate::args::{FaceArgs, LightingArg, OcclusionArg, SceneArgs, TemplateArg, ViewArg};

/// Draws a front view or template.
pub fn face(args: &FaceArgs) -> anyhow::Result<()> {
    let spec = super::require_gauge(&args.source)?;
    let image = match args.template {
        Some(t) => {
            let kind = match t {
                TemplateArg::Color => TemplateKind::Color,
                TemplateArg::ScaleLines => TemplateKind::ScaleLines,
            };
            render_template(&spec, kind, args.size)?
        }
        None => {
            let value = args.value.ok_or_else(|| {
                anyhow::anyhow!(
                    "give --value V (the scale is {} .. {} {})",
                    spec.scale.min,
                    spec.scale.max,
                    spec.unit
                )
            })?;
            spec.check_value(value)?;
            render_face(&spec, value, args.size)?
        }
    };
    super::save_image(&image, &args.out)
}

/// Renders a simulated camera view and its ground truth.
pub fn scene(args: &SceneArgs) -> anyhow::Result<()> {
    let spec = super::load_gauge(&args.source)?;
    if let (Some(spec), Some(v)) = (&spec, args.value) {
        spec.check_value(v)?;
    }
    let families = super::parse_families(&args.families)?;
    if spec.is_some() && !families.is_empty() {
        anyhow::bail!("--families chooses a random design; it does not go with --gauge or --spec");
    }
    if args.value.is_some() && spec.is_none() {
        anyhow::bail!(
            "--value needs --gauge NAME or --spec FILE (a random design has no known scale)"
        );
    }
    if !(16..=4096).contains(&args.width) || !(16..=4096).contains(&args.height) {
        anyhow::bail!("--width and --height must lie in 16..4096 pixels");
    }
    if let Some(z) = args.zoom
        && !(1.0..=20.0).contains(&z)
    {
        anyhow::bail!("--zoom must lie in 1..20 (got {z})");
    }
    for (name, v, lo, hi) in [
        ("--distance-m", args.distance_m, 0.5, 20.0),
        ("--height-m", args.height_m, 0.2, 3.0),
    ] {
        if let Some(v) = v
            && !(lo..=hi).contains(&v)
        {
            anyhow::bail!("{name} must lie in {lo}..{hi} (got {v})");
        }
    }
    let view = match (args.pan_deg, args.tilt_deg, args.zoom) {
        (Some(pan_deg), Some(tilt_deg), Some(zoom)) => View::Manual {
            pan_deg,
            tilt_deg,
            zoom,
        },
        _ => match args.view {
            ViewArg::Wide => View::Wide,
            ViewArg::Zoomed => View::Zoomed,
        },
    };
    let request = SceneRequest {
        gauge: match spec {
            Some(s) => GaugeChoice::Spec(Box::new(s)),
            None => GaugeChoice::Random(families),
        },
        value: args.value,
        lighting: args.lighting.map(lighting),
        occlusion: Some(occlusion(args.occlusion)),
        view,
        distance_m: args.distance_m,
        gauge_height_m: args.height_m,
        yaw_deg: None,
        size_px: [args.width, args.height],
        extra_gauges: 0,
        extra_families: Vec::new(),
        round_decoys: args.round_decoys,
    };
    let frame = gaugebot_sim::render_frame(args.seed, &request, &RenderOptions::default())?;
    super::save_image(&frame.image, &args.out)?;
    if let Some(path) = &args.truth {
        super::write_text(path, &serde_json::to_string_pretty(&frame.truth)?)?;
    }
    Ok(())
}

/// The library's lighting scene for a command-line value.
pub fn lighting(arg: LightingArg) -> LightingScene {
    match arg {
        LightingArg::Indoor => LightingScene::Indoor,
        LightingArg::Morning => LightingScene::Morning,
        LightingArg::Noon => LightingScene::Noon,
        LightingArg::Afternoon => LightingScene::Afternoon,
    }
}

fn occlusion(arg: OcclusionArg) -> Occlusion {
    match arg {
        OcclusionArg::None => Occlusion::None,
        OcclusionArg::Slight => Occlusion::Slight,
        OcclusionArg::Serious => Occlusion::Serious,
    }
}
