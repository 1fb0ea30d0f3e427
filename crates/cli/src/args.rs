//! Command-line syntax (clap derive). Flag names are interfaces users' scripts rely on.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Reads analog pointer gauges from an inspection robot's PTZ camera, and simulates them.
#[derive(Debug, Parser)]
#[command(name = "gaugebot", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// List the built-in gauge types.
    Gauges(GaugesArgs),
    /// Render a gauge face or a whole camera view.
    Render(RenderArgs),
    /// Write a simulated dataset (images and labels.jsonl).
    Dataset(DatasetArgs),
    /// Read gauges in zoomed views.
    Read(ReadArgs),
    /// Find gauges in wide views (the detector used for camera alignment).
    Detect(DetectArgs),
    /// Train the gauge detector on simulated datasets.
    TrainDetector(TrainDetectorArgs),
    /// Benchmarks that print tables.
    Bench(BenchArgs),
}

/// `gaugebot detect`.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Images (wide views; any size).
    #[arg(required = true, value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// One JSON line per image instead of text.
    #[arg(long)]
    pub json: bool,
    /// Lowest score reported.
    #[arg(long, default_value_t = 0.5)]
    pub threshold: f32,
    /// Detector weights (default: the committed models/detector.gbdw).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Write each image with its detections drawn into DIR.
    #[arg(long, value_name = "DIR")]
    pub annotate: Option<PathBuf>,
    /// Longer side of the network input for images larger than it, pixels (larger finds
    /// smaller gauges, slower).
    #[arg(long, value_name = "PX", default_value_t = gaugebot_detect::DEFAULT_INPUT_LONG_SIDE_PX)]
    pub input: usize,
    /// Smaller images are enlarged to this longer side only, pixels.
    #[arg(long, value_name = "PX", default_value_t = 416)]
    pub min_input: usize,
    /// Drop a box with more than this share of its area inside a better one (a gauge's hub
    /// or print scored as a gauge); 1 keeps them all.
    #[arg(long, value_name = "SHARE", default_value_t = 0.6)]
    pub max_inside: f32,
    /// Non-maximum suppression: a box overlapping a better one by more than this IoU is
    /// dropped.
    #[arg(long, value_name = "IOU", default_value_t = 0.3)]
    pub nms_iou: f32,
}

/// `gaugebot train-detector`.
#[derive(Debug, Args)]
pub struct TrainDetectorArgs {
    /// Dataset folders from `gaugebot dataset --task detect` (repeatable).
    #[arg(long = "data", required = true, value_name = "DIR")]
    pub data: Vec<PathBuf>,
    /// Output weights; the checkpoint goes to OUT.ckpt and the loss log to OUT.log.csv.
    #[arg(long, value_name = "WEIGHTS")]
    pub out: PathBuf,
    /// Continue from OUT.ckpt.
    #[arg(long)]
    pub resume: bool,
    /// Start a new stage from these weights (e.g. larger crops after small ones).
    #[arg(long, value_name = "WEIGHTS", conflicts_with = "resume")]
    pub init: Option<PathBuf>,
    /// Step to stop at (across resumptions).
    #[arg(long, default_value_t = 4000)]
    pub steps: usize,
    /// Crops per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Side of the square training crops, pixels (multiple of 32).
    #[arg(long, default_value_t = 224)]
    pub input: usize,
    /// Longer side of the frames at inference, pixels: crops are cut at this scale (with
    /// random rescaling around it), so gauges have the sizes the detector will meet
    /// (`gaugebot detect --input`; every stage of the committed weights used 416).
    #[arg(long, value_name = "PX", default_value_t = gaugebot_detect::DEFAULT_INPUT_LONG_SIDE_PX)]
    pub inference_side: usize,
    /// Chance that a crop blows a large gauge up to fill it (close-ups, the servo's last
    /// zoomed-in steps).
    #[arg(long, default_value_t = 0.2)]
    pub fill_chance: f32,
    /// Largest share of the crop's side a filled gauge takes (above 1 its rim is cut, as in
    /// tight close-up crops).
    #[arg(long, default_value_t = 1.08)]
    pub fill_max: f32,
    /// Chance that a crop is seen through a lower resolution (shrunk 1.5-4.5 times and
    /// enlarged again, as a small camera crop letterboxed up to the input).
    #[arg(long, default_value_t = 0.25)]
    pub soften_chance: f32,
    /// Chance that a crop is JPEG-compressed (quality 20-85).
    #[arg(long, default_value_t = 0.3)]
    pub jpeg_chance: f32,
    /// A type-head stage on trained weights (--init or --resume): only the output layers'
    /// class rows learn, so the boxes and objectness stay exactly as they were.
    #[arg(long)]
    pub type_head_only: bool,
    /// Add the stride-8 head for small gauges to the network (--init weights without it, or
    /// a new network): fresh layers and three anchors clustered from the small training boxes.
    #[arg(long = "add-stride8-head")]
    pub add_stride8_head: bool,
    /// A stride-8 head stage: only that head learns, so the paper's two heads give exactly
    /// what they gave (with --add-stride8-head, or weights that have the head).
    #[arg(long = "stride8-head-only")]
    pub stride8_head_only: bool,
    /// Weighs up confident false objects in the loss: a prediction of an object that is not
    /// there counts 1 + GAIN * p^2 times (p its objectness); 0 is the plain YOLOv3 loss.
    #[arg(long, value_name = "GAIN", default_value_t = 0.0)]
    pub hard_negative_gain: f32,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Warm-up steps.
    #[arg(long, default_value_t = 200)]
    pub warmup: usize,
    /// Step from which the rate falls along a cosine to 5 % at --steps (default: 70 % of
    /// --steps; `--decay-from` equal to --steps keeps it constant).
    #[arg(long, value_name = "STEP")]
    pub decay_from: Option<usize>,
    /// Seed of the crops' draws.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Minutes between checkpoints.
    #[arg(long, default_value_t = 3.0)]
    pub checkpoint_minutes: f64,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `gaugebot bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Which benchmark.
    #[command(subcommand)]
    pub what: BenchWhat,
}

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchWhat {
    /// Reading accuracy and speed: simulated paper conditions and the real photos.
    Read(BenchReadArgs),
    /// Detection: ROC, occlusion, unseen designs, real photos, HOG-SVM baseline, speed.
    Detect(BenchDetectArgs),
}

/// `gaugebot bench detect`.
#[derive(Debug, Args)]
pub struct BenchDetectArgs {
    /// JSON instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Simulated test frames (the unseen-design set has half as many).
    #[arg(long, default_value_t = 400)]
    pub count: usize,
    /// Seed of the test set (training used other seeds).
    #[arg(long, default_value_t = 90210)]
    pub seed: u64,
    /// Detector weights (default: the committed models/detector.gbdw).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// Real photos folder (default: testdata/real).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Skip the HOG-SVM baseline (its training takes minutes).
    #[arg(long)]
    pub no_baseline: bool,
    /// Longer side of the detector's input for images larger than it, pixels.
    #[arg(long, value_name = "PX", default_value_t = gaugebot_detect::DEFAULT_INPUT_LONG_SIDE_PX)]
    pub input: usize,
    /// Smaller images are enlarged to this longer side only, pixels.
    #[arg(long, value_name = "PX", default_value_t = 416)]
    pub min_input: usize,
    /// Drop a box with more than this share of its area inside a better one (a gauge's hub
    /// or print scored as a gauge); 1 keeps them all.
    #[arg(long, value_name = "SHARE", default_value_t = 0.6)]
    pub max_inside: f32,
    /// Non-maximum suppression: a box overlapping a better one by more than this IoU is
    /// dropped.
    #[arg(long, value_name = "IOU", default_value_t = 0.3)]
    pub nms_iou: f32,
    /// Write the ROC curve here.
    #[arg(long, value_name = "PNG", default_value = "docs/detect-roc.png")]
    pub roc_png: PathBuf,
    /// Write every frame with a missed gauge or a false positive (at the score threshold)
    /// here, boxes drawn (green found, red missed, orange false, grey not counted), with
    /// `failures.jsonl` listing them.
    #[arg(long, value_name = "DIR")]
    pub failures: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `gaugebot bench read`.
#[derive(Debug, Args)]
pub struct BenchReadArgs {
    /// JSON instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Simulated images per cell (gauge type x condition).
    #[arg(long, default_value_t = 100)]
    pub count: usize,
    /// Seed of the simulated images.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Only this gauge among the simulated cells (repeatable; default: the three paper types
    /// and the water-meter sub-dial).
    #[arg(long = "gauge", value_name = "NAME", value_parser = crate::cmd::bench::BENCH_TYPES)]
    pub gauges: Vec<String>,
    /// Only the real photos.
    #[arg(long, conflicts_with = "sim_only")]
    pub real_only: bool,
    /// Only the simulated conditions.
    #[arg(long)]
    pub sim_only: bool,
    /// Folder of the real photos (default: this source tree's testdata/real).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Write each unseen-design view into DIR with its spec (template taken away), the
    /// truth and the reading, to look at what went wrong with `gaugebot read --spec`.
    #[arg(long, value_name = "DIR")]
    pub save_unseen: Option<PathBuf>,
    /// Read the unseen-design views a run with `--save-unseen DIR` wrote, each with its
    /// saved spec and scored against its saved truth, instead of rendering them again
    /// (seconds instead of minutes: to compare a change to the reader on the same views).
    /// The other simulated cells then run only when named with `--gauge`.
    #[arg(long, value_name = "DIR", conflicts_with = "save_unseen")]
    pub views: Option<PathBuf>,
    /// Hide progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// `gaugebot read`.
#[derive(Debug, Args)]
pub struct ReadArgs {
    /// Images of one gauge each (zoomed views).
    #[arg(required = true, value_name = "IMAGE")]
    pub images: Vec<PathBuf>,
    /// Gauge type.
    #[command(flatten)]
    pub source: GaugeSource,
    /// One JSON object per image and line.
    #[arg(long)]
    pub json: bool,
    /// Write each image with the dial, scale region, pointer and reading drawn on it.
    #[arg(long, value_name = "DIR")]
    pub annotate: Option<PathBuf>,
}

/// `gaugebot gauges`.
#[derive(Debug, Args)]
pub struct GaugesArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write each built-in type's TOML spec into this folder, to copy and edit.
    #[arg(long, value_name = "DIR")]
    pub export: Option<PathBuf>,
}

/// Choice of gauge type: a built-in name or a spec file.
#[derive(Debug, Args, Clone)]
#[group(multiple = false)]
pub struct GaugeSource {
    /// Built-in gauge type (see `gaugebot gauges`).
    #[arg(long, value_name = "NAME")]
    pub gauge: Option<String>,
    /// Gauge spec TOML file.
    #[arg(long, value_name = "FILE")]
    pub spec: Option<PathBuf>,
}

/// `gaugebot render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// What to render.
    #[command(subcommand)]
    pub what: RenderWhat,
}

/// `gaugebot render face|scene`.
#[derive(Debug, Subcommand)]
pub enum RenderWhat {
    /// An anti-aliased front view of a gauge, or one of the reader's templates.
    Face(FaceArgs),
    /// A camera view of a simulated scene, with ground truth.
    Scene(SceneArgs),
}

/// Which front-view template to draw.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum TemplateArg {
    /// The colour template: the front view without the pointer.
    Color,
    /// Black scale lines on white.
    ScaleLines,
}

/// `gaugebot render face`.
#[derive(Debug, Args)]
pub struct FaceArgs {
    /// Gauge type.
    #[command(flatten)]
    pub source: GaugeSource,
    /// Value the pointer shows (not needed with --template).
    #[arg(long, allow_negative_numbers = true)]
    pub value: Option<f64>,
    /// Output PNG.
    #[arg(long, value_name = "F.png")]
    pub out: PathBuf,
    /// Side of the square image, pixels.
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Draw a reader template instead of the face.
    #[arg(long)]
    pub template: Option<TemplateArg>,
}

/// Lighting scenes of the seed paper.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum LightingArg {
    /// Indoor, ceiling lamps.
    Indoor,
    /// Outdoor 9:00.
    Morning,
    /// Outdoor 12:00.
    Noon,
    /// Outdoor 16:00.
    Afternoon,
}

/// Occlusion levels.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum OcclusionArg {
    /// Nothing in front of the dial.
    None,
    /// 5-25 % of the dial hidden.
    Slight,
    /// 40-80 % hidden.
    Serious,
}

/// Camera views.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ViewArg {
    /// Wide view as aimed from the map (detection).
    Wide,
    /// Zoomed view after camera alignment (reading).
    Zoomed,
}

/// `gaugebot render scene`.
#[derive(Debug, Args)]
pub struct SceneArgs {
    /// Seed: the same seed gives the same image.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Gauge type (default: a random design).
    #[command(flatten)]
    pub source: GaugeSource,
    /// Design families a random gauge is drawn from when no type is given, comma-separated
    /// (default: every family).
    #[arg(long, value_delimiter = ',')]
    pub families: Vec<String>,
    /// Value the gauge shows (default: drawn from the seed).
    #[arg(long, allow_negative_numbers = true)]
    pub value: Option<f64>,
    /// Pan of the head, degrees, positive right (with --tilt-deg and --zoom).
    #[arg(long, allow_negative_numbers = true, requires_all = ["tilt_deg", "zoom"])]
    pub pan_deg: Option<f64>,
    /// Tilt of the head, degrees, positive up.
    #[arg(long, allow_negative_numbers = true, requires_all = ["pan_deg", "zoom"])]
    pub tilt_deg: Option<f64>,
    /// Optical zoom factor, 1..20.
    #[arg(long, requires_all = ["pan_deg", "tilt_deg"])]
    pub zoom: Option<f64>,
    /// Camera view when no explicit pose is given.
    #[arg(long, value_enum, default_value_t = ViewArg::Wide, conflicts_with = "pan_deg")]
    pub view: ViewArg,
    /// Lighting scene (default: drawn from the seed).
    #[arg(long, value_enum)]
    pub lighting: Option<LightingArg>,
    /// Occlusion of the gauge.
    #[arg(long, value_enum, default_value_t = OcclusionArg::None)]
    pub occlusion: OcclusionArg,
    /// Distance from the robot to the gauge, metres (1-5; default from the seed).
    #[arg(long)]
    pub distance_m: Option<f64>,
    /// Height of the gauge above the floor, metres (default 1.1-1.5 from the seed).
    #[arg(long)]
    pub height_m: Option<f64>,
    /// Round objects that are not gauges added beyond the usual clutter (as `dataset
    /// --round-decoys`).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub round_decoys: usize,
    /// Image width, pixels.
    #[arg(long, default_value_t = 768)]
    pub width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 432)]
    pub height: u32,
    /// Output image (PNG or JPEG by extension).
    #[arg(long, value_name = "F.png")]
    pub out: PathBuf,
    /// Ground-truth JSON output.
    #[arg(long, value_name = "F.json")]
    pub truth: Option<PathBuf>,
}

/// Dataset tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TaskArg {
    /// Wide views for detection, with negatives and occlusion.
    Detect,
    /// Zoomed views for reading.
    Read,
}

/// `gaugebot dataset`.
#[derive(Debug, Args)]
pub struct DatasetArgs {
    /// Detection or reading.
    #[arg(long, value_enum)]
    pub task: TaskArg,
    /// Number of images.
    #[arg(long)]
    pub count: usize,
    /// Seed of the whole set; image i uses a sub-seed of it.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder (created; existing labels.jsonl is refused unless --overwrite).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Gauge type for every image (default: detect uses random designs, read uses the
    /// built-in types that have templates).
    #[command(flatten)]
    pub source: GaugeSource,
    /// Design families to draw random gauges from (detect), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub families: Vec<String>,
    /// Rays per pixel along each axis (1 renders about four times faster than 2).
    #[arg(long, default_value_t = 2)]
    pub samples: u32,
    /// Round objects that are not gauges (handwheels, rings, discs, lamps) added to every
    /// detect frame beyond the usual clutter: hard negatives for training.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub round_decoys: usize,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    pub overwrite: bool,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
}
