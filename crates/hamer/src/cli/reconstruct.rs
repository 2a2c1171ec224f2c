//! `hamer reconstruct`: 3D hands from images, as HaMeR's `demo.py`, with per-hand
//! JSON results, optional OBJ meshes and ray-traced renders (crates/render).
//!
//! Hands come from MediaPipe Hands (crates/detect) unless boxes or keypoints are given;
//! they are reconstructed by HaMeR's network (`--method network`, with a checkpoint) or by
//! fitting the hand model to the detector's landmarks (`--method fit`, [`hamer::landmark_fit`],
//! no checkpoint).
//!
//! The run has four phases so that a bad input never leaves partial output:
//! 1. read the model, every image and every box (detecting hands where asked), and build all
//!    crops (any unreadable image or bad box stops the run here, before anything is written);
//! 2. the network on all crops, in batches, or the landmark fit of every hand;
//! 3. every output file is produced in memory: the JSON documents of
//!    [`hamer::output`], OBJ meshes, and PNGs drawn by [`render::figure_views`];
//! 4. the files are written, each atomically (`outfile`); if a write fails, the
//!    files already written by this run are removed again.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use data::boxes::{load_detections_json, load_keypoint_boxes, HandBox, KeypointBoxes};
use data::camera::Intrinsics;
use hamer::checkpoint;
use data::preprocess::{load_rgb, preprocess_hand, CropInfo, HandCrop, DEFAULT_RESCALE_FACTOR};
use detect::hands::{suppress_duplicates, HandDetector, Options, DUPLICATE_LANDMARK_DISTANCE};
use hamer::inference::{reconstruct_crops, HandReconstruction};
use hamer::landmark_fit::{LandmarkFitter, Landmarks};
use hamer::model::Hamer;
use hamer::output::{to_json_text, HandOutput, HandSummary, ImageSummary, RunSummary, METHOD_FIT, METHOD_NETWORK};
use rayon::prelude::*;
use image::RgbImage;
use render::{RenderSettings, View};

use super::image_paths;

/// Reconstruct hands in images: MANO parameters, cameras, keypoints, meshes and renders.
///
/// For every hand `k` of an image `<stem>.<ext>` it writes `<stem>_<k>.json` (MANO
/// parameters as rotation matrices and axis-angle, betas, pred_cam, the camera translation
/// for the crop and the full image, the focal length used, 21 keypoints in 3D and in image
/// pixels, the 778 vertices, whether it is a right hand), `<stem>_<k>_front.png` (the hand
/// over the image), with `--side-view` / `--top-view` `<stem>_<k>_side.png` /
/// `<stem>_<k>_top.png`, with `--save-mesh` `<stem>_<k>.obj` (camera frame, full-image
/// translation applied), with `--save-gltf` `<stem>_<k>.glb` (the same mesh as a rigged glTF
/// 2.0 hand: skeleton, skin, pose correctives, see `mano::gltf`), with `--full-frame` `<stem>_all.png` (all hands over the image);
/// and a run summary `summary.json`. Both JSON documents carry a `schema_version` (1); their
/// fields, units and frames are documented with the library's `hamer::output` module.
///
/// Hands are found by MediaPipe Hands (the models `cargo xtask setup` installs; boxes from
/// the landmarks' extent as HaMeR's demo boxes ViTPose's keypoints, left hands flipped, one
/// hand seen twice kept once), unless they come from `--boxes` (a JSON object mapping an image
/// file name to a list of `{"bbox": [x0, y0, x1, y1], "right": true|false}`; `hamer detect`
/// writes one), from `--keypoints` (OpenPose or COCO-WholeBody style 2D hand keypoints, boxed
/// as HaMeR's demo does), or from `--whole-image` (one right hand filling each image).
///
/// `--method network` (the default with `--checkpoint`) runs HaMeR's network. `--method fit`
/// (the default without) needs no checkpoint and no MANO file: it fits the hand model
/// (`--mano builtin` or a MANO file) to the detector's landmarks, the 21 metric landmarks for
/// articulation and shape and the 21 image landmarks for placement. It is an optimisation on
/// a detector's keypoints, not HaMeR; its outputs have the same files and fields. Its
/// landmarks come from the detector, or from a `--boxes` file written by `hamer detect`
/// (its `keypoints_2d` and `world_keypoints`), so a run can fit hands detected earlier.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer reconstruct --images photos/ --side-view --top-view --full-frame --out out/\n  hamer reconstruct --checkpoint hamer.safetensors --images photos/ --out out/\n  hamer reconstruct --checkpoint hamer.safetensors --images photos/ --boxes boxes.json --out out/\n  hamer reconstruct --checkpoint tiny.safetensors --mano builtin --images a.jpg b.png \\\n      --intrinsics 1000,1000,320,240 --side-view --save-mesh --out out/\n  hamer reconstruct --images photos/ --save-gltf --out out/   # rigged .glb hands for Blender"
)]
pub struct ReconstructArgs {
    /// Checkpoint (safetensors, official key names); needed by `--method network`.
    #[arg(long, value_name = "FILE")]
    checkpoint: Option<PathBuf>,
    /// `network` (HaMeR, needs --checkpoint) or `fit` (the hand model fitted to the detected
    /// landmarks). Default: network with a checkpoint, fit without.
    #[arg(long, value_enum)]
    method: Option<Method>,
    /// Model config (JSON or a preset name); optional when the checkpoint stores one.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// MANO right-hand model file (.pkl or .npz), or `builtin` for the built-in synthetic hand.
    #[arg(long, value_name = "PATH|builtin", default_value = "builtin")]
    mano: String,
    /// Image files, or one folder (its .png/.jpg/.jpeg files, sorted by name).
    #[arg(long, value_name = "FILES|DIR", num_args = 1.., required = true)]
    images: Vec<PathBuf>,
    /// Hand boxes per image file name (JSON) instead of detecting them.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["keypoints", "whole_image"])]
    boxes: Option<PathBuf>,
    /// 2D hand keypoints (OpenPose JSON or COCO-WholeBody style) to derive boxes from, instead
    /// of detecting them.
    #[arg(long, value_name = "FILE", conflicts_with = "whole_image")]
    keypoints: Option<PathBuf>,
    /// One right hand filling each image, instead of detecting hands.
    #[arg(long)]
    whole_image: bool,
    #[command(flatten)]
    detector: super::DetectorArgs,
    /// Box padding factor (HaMeR's demo: 2.0).
    #[arg(long, default_value_t = DEFAULT_RESCALE_FACTOR)]
    rescale_factor: f32,
    /// Hands per network batch.
    #[arg(long, default_value_t = 8)]
    batch_size: usize,
    /// Real camera intrinsics `fx,fy,cx,cy` (pixels): the translation is also solved for them.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    intrinsics: Option<String>,
    /// Also render each hand from the side.
    #[arg(long)]
    side_view: bool,
    /// Also render each hand from the top.
    #[arg(long)]
    top_view: bool,
    /// Write each hand's mesh as OBJ.
    #[arg(long)]
    save_mesh: bool,
    /// Write each hand as a rigged glTF 2.0 file (`<stem>_<k>.glb`: skeleton, skin weights,
    /// pose correctives as morph targets; camera frame turned to glTF's +Y up, full-image
    /// translation applied) for Blender, three.js and game engines.
    #[arg(long)]
    save_gltf: bool,
    /// Also render all hands of an image together over it.
    #[arg(long)]
    full_frame: bool,
    /// Also compose a figure sheet of the run (PNG): one row per image, columns input |
    /// hands found (landmarks, or boxes) | mesh over the image | side | top.
    #[arg(long, value_name = "FILE")]
    sheet: Option<PathBuf>,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// How hands are reconstructed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Method {
    /// HaMeR's network (needs --checkpoint).
    Network,
    /// The hand model fitted to the detector's landmarks.
    Fit,
}

/// Where the hands come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum HandSource {
    Detector,
    Boxes,
    Keypoints,
    WholeImage,
}

impl HandSource {
    fn of(args: &ReconstructArgs) -> Self {
        match (&args.boxes, &args.keypoints, args.whole_image) {
            (Some(_), _, _) => HandSource::Boxes,
            (None, Some(_), _) => HandSource::Keypoints,
            (None, None, true) => HandSource::WholeImage,
            (None, None, false) => HandSource::Detector,
        }
    }

    /// The name `summary.json` gives it.
    fn name(self) -> &'static str {
        match self {
            HandSource::Detector => "detector",
            HandSource::Boxes => "boxes",
            HandSource::Keypoints => "keypoints",
            HandSource::WholeImage => "whole_image",
        }
    }
}

/// One input image with its hands.
struct ImageJob {
    path: PathBuf,
    stem: String,
    image: RgbImage,
    boxes: Vec<HandBox>,
    /// The detector's landmarks of each box (detected hands only, else empty).
    landmarks: Vec<Landmarks>,
}

/// What reconstructs the hands (phase 2).
enum Reconstructor {
    Network(Box<Hamer>),
    Fit(Box<LandmarkFitter>),
}

/// Parses `fx,fy,cx,cy`.
fn parse_intrinsics(text: &str) -> anyhow::Result<Intrinsics> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--intrinsics {text}: expected four numbers fx,fy,cx,cy"))?;
    let [fx, fy, cx, cy] = values[..] else {
        bail!(
            "--intrinsics {text}: expected four numbers fx,fy,cx,cy, got {}",
            values.len()
        );
    };
    if !(values.iter().all(|v| v.is_finite()) && fx > 0.0 && fy > 0.0) {
        bail!("--intrinsics {text}: fx and fy must be positive and all values finite");
    }
    Ok(Intrinsics { fx, fy, cx, cy })
}

fn load_mano(arg: &str) -> anyhow::Result<mano::ManoModel> {
    if arg == "builtin" {
        return Ok(mano::ManoModel::builtin(mano::Side::Right));
    }
    let model =
        mano::ManoModel::from_path(arg).with_context(|| format!("loading the MANO model {arg}"))?;
    if model.side != mano::Side::Right {
        bail!("MANO model {arg} is a left hand; HaMeR reconstructs every hand with the right-hand model (MANO_RIGHT)");
    }
    Ok(model)
}

/// Runs `hamer reconstruct`.
pub fn run(args: ReconstructArgs) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    // Phase 1: everything that can be wrong with the inputs.
    let device = torch_env::device::parse_device(&args.device)?;
    if args.batch_size == 0 {
        bail!("--batch-size must be at least 1");
    }
    let source = HandSource::of(&args);
    let method = match (args.method, &args.checkpoint) {
        (Some(Method::Network), None) => bail!("--method network needs --checkpoint (or use --method fit, which needs none)"),
        (Some(method), _) => method,
        (None, Some(_)) => Method::Network,
        (None, None) => Method::Fit,
    };
    if method == Method::Fit && matches!(source, HandSource::Keypoints | HandSource::WholeImage) {
        bail!(
            "--method fit fits the hand model to the detector's landmarks, so it cannot take hands from {}; leave it out to detect hands, or give --boxes a file written by `hamer detect`",
            if source == HandSource::Keypoints { "--keypoints" } else { "--whole-image" }
        );
    }
    let intrinsics = args.intrinsics.as_deref().map(parse_intrinsics).transpose()?;
    let config = args.config.as_deref().map(hamer::model::Config::from_name_or_file).transpose()?;
    let mano_model = load_mano(&args.mano)?;
    let reconstructor = match (&args.checkpoint, method) {
        (Some(path), Method::Network) => Reconstructor::Network(Box::new(
            checkpoint::load(path, config.as_ref(), &mano_model, device).with_context(|| format!("loading {}", path.display()))?,
        )),
        (_, _) => Reconstructor::Fit(Box::new(LandmarkFitter::new(&mano_model)?)),
    };
    let detector = match source {
        HandSource::Detector => {
            let opts = args.detector.options()?;
            Some((args.detector.detector(device)?, opts))
        }
        _ => None,
    };
    let jobs = image_jobs(&args, detector.as_ref(), method == Method::Fit)?;

    // Phase 2: the network on every crop, or the fit of every detected hand.
    let num_boxes: usize = jobs.iter().map(|j| j.boxes.len()).sum();
    let hands: Vec<HandReconstruction> = match &reconstructor {
        Reconstructor::Network(model) => {
            let mut crops: Vec<HandCrop> = Vec::with_capacity(num_boxes);
            for job in &jobs {
                for (k, hand) in job.boxes.iter().enumerate() {
                    let crop = preprocess_hand(&job.image, hand, args.rescale_factor)
                        .with_context(|| format!("{}: hand {k}", job.path.display()))?;
                    crops.push(crop);
                }
            }
            let progress = progress_bar(jobs.len() > 1, crops.len(), "network", "hands");
            let hands = reconstruct_crops(model, &crops, args.batch_size, intrinsics.as_ref(), |done| {
                progress.set_position(done as u64)
            })?;
            progress.finish_and_clear();
            hands
        }
        Reconstructor::Fit(fitter) => {
            let mut work = Vec::with_capacity(num_boxes);
            for job in &jobs {
                for (k, (hand, landmarks)) in job.boxes.iter().zip(&job.landmarks).enumerate() {
                    let crop = CropInfo::new(hand, job.image.width(), job.image.height(), args.rescale_factor)
                        .with_context(|| format!("{}: hand {k}", job.path.display()))?;
                    work.push((job, k, crop, landmarks));
                }
            }
            let progress = progress_bar(jobs.len() > 1, work.len(), "fit", "hands");
            let fitted: Vec<anyhow::Result<HandReconstruction>> = work
                .par_iter()
                .map(|(job, k, crop, landmarks)| {
                    let hand = fitter
                        .fit(landmarks, crop, intrinsics.as_ref())
                        .with_context(|| format!("{}: fitting hand {k}", job.path.display()));
                    progress.inc(1);
                    hand
                })
                .collect();
            progress.finish_and_clear();
            fitted.into_iter().collect::<anyhow::Result<_>>()?
        }
    };

    // Phase 3: every output in memory.
    let outputs = Outputs::new(&args, &mano_model);
    let mut files: Vec<(PathBuf, Vec<u8>)> = Vec::new();
    let mut summary_images = Vec::new();
    let mut sheet_rows = Vec::new();
    let mut next = 0;
    let progress = progress_bar(jobs.len() > 1, jobs.len(), "outputs", "images");
    for job in &jobs {
        let these = &hands[next..next + job.boxes.len()];
        next += job.boxes.len();
        summary_images.push(outputs.image(job, these, &mut files)?);
        if args.sheet.is_some() {
            sheet_rows.push(sheet_row(job, these, &mano_model.faces)?);
        }
        progress.inc(1);
    }
    progress.finish_and_clear();
    if let Some(path) = &args.sheet {
        files.push((path.clone(), sheet_png(method, &jobs, sheet_rows)?));
    }
    let summary = RunSummary {
        schema_version: hamer::output::SCHEMA_VERSION,
        method: match method {
            Method::Network => METHOD_NETWORK,
            Method::Fit => METHOD_FIT,
        }
        .into(),
        hands_from: source.name().into(),
        checkpoint: match &reconstructor {
            Reconstructor::Network(_) => args.checkpoint.as_ref().map(|p| p.display().to_string()),
            Reconstructor::Fit(_) => None,
        },
        config: match &reconstructor {
            Reconstructor::Network(model) => Some(model.config().clone()),
            Reconstructor::Fit(_) => None,
        },
        mano: args.mano.clone(),
        device: args.device.clone(),
        rescale_factor: args.rescale_factor,
        batch_size: args.batch_size,
        intrinsics: intrinsics.map(|k| [k.fx, k.fy, k.cx, k.cy]),
        num_images: jobs.len(),
        num_hands: hands.len(),
        seconds: started.elapsed().as_secs_f64(),
        images: summary_images,
    };
    files.push((args.out.join("summary.json"), to_json_text(&summary).into_bytes()));

    // Phase 4: write.
    write_all(&args.out, &files)?;
    eprintln!("{} hands in {} images written to {}", hands.len(), jobs.len(), args.out.display());
    Ok(())
}

/// Every image of `--images` with its hand boxes (phase 1), detected with `detector` when
/// the hands come from the detector.
fn image_jobs(args: &ReconstructArgs, detector: Option<&(HandDetector, Options)>, fit: bool) -> anyhow::Result<Vec<ImageJob>> {
    let paths = image_paths(&args.images)?;
    // With the detector's landmarks where the file is a `hamer detect` output: needed by the
    // fit, only shown on the sheet by the network.
    let boxes_file = args.boxes.as_deref().map(load_detections_json).transpose()?;
    let keypoint_boxes = args.keypoints.as_deref().map(load_keypoint_boxes).transpose()?;
    if let (Some(KeypointBoxes::Image(_)), Some(file), true) = (&keypoint_boxes, &args.keypoints, paths.len() > 1) {
        bail!("--keypoints file {} describes one image but {} images were given", file.display(), paths.len());
    }
    let mut jobs = Vec::with_capacity(paths.len());
    let mut stems = BTreeMap::new();
    let progress = progress_bar(detector.is_some() && paths.len() > 1, paths.len(), "detect", "images");
    for path in paths {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let stem = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some(other) = stems.insert(stem.clone(), path.clone()) {
            bail!(
                "images {} and {} share the name stem {stem:?}; their outputs would collide",
                other.display(),
                path.display()
            );
        }
        let image = load_rgb(&path)?;
        let mut landmarks = Vec::new();
        let boxes = match (&boxes_file, &keypoint_boxes, detector) {
            (Some(map), _, _) => {
                let hands = map.get(&name).map(Vec::as_slice).unwrap_or_default();
                let found: Vec<Option<Landmarks>> = hands
                    .iter()
                    .map(|h| Some(Landmarks { image: h.keypoints_2d?, world: h.world_keypoints?, right: h.hand.right }))
                    .collect();
                // Every hand of the image with its landmarks, or none (boxes only).
                if found.iter().all(Option::is_some) {
                    landmarks = found.into_iter().flatten().collect();
                } else if fit {
                    let k = found.iter().position(Option::is_none).unwrap_or_default();
                    bail!(
                        "--method fit needs the detector's landmarks, but hand {k} of {name} in {} has no `keypoints_2d` and `world_keypoints` (write the file with `hamer detect`, or give --checkpoint for the network)",
                        args.boxes.as_deref().map(Path::display).map(|d| d.to_string()).unwrap_or_default()
                    );
                }
                hands.iter().map(|h| h.hand).collect()
            }
            (None, Some(KeypointBoxes::Image(b)), _) => b.clone(),
            (None, Some(KeypointBoxes::Images(map)), _) => map.get(&name).cloned().unwrap_or_default(),
            (None, None, Some((detector, opts))) => {
                let found = detector.detect(&image, opts).with_context(|| format!("detecting hands in {}", path.display()))?;
                let mut boxes = Vec::new();
                for (k, hand) in suppress_duplicates(found, DUPLICATE_LANDMARK_DISTANCE).iter().enumerate() {
                    // A hand whose landmarks span no area (or are not finite) has no box.
                    match HandBox::new(hand.bbox, hand.right) {
                        Ok(b) => {
                            boxes.push(b);
                            landmarks.push(Landmarks::from_detection(hand));
                        }
                        Err(e) => eprintln!("{}: detected hand {k} left out: {e}", path.display()),
                    }
                }
                boxes
            }
            (None, None, None) => vec![HandBox::full_image(image.width(), image.height())?],
        };
        jobs.push(ImageJob { path, stem, image, boxes, landmarks });
        progress.inc(1);
    }
    progress.finish_and_clear();
    Ok(jobs)
}

/// A progress bar over `len` `unit`s, drawn only when `shown`.
fn progress_bar(shown: bool, len: usize, prefix: &'static str, unit: &str) -> indicatif::ProgressBar {
    let bar = if shown { indicatif::ProgressBar::new(len as u64) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!("{{prefix}} [{{bar:30}}] {{pos}}/{{len}} {unit} ({{elapsed}})"))
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    bar.set_prefix(prefix);
    bar
}

/// What phase 3 makes of each image's hands, as the flags ask.
struct Outputs<'a> {
    out: &'a std::path::Path,
    faces: &'a [[u32; 3]],
    rescale_factor: f32,
    save_mesh: bool,
    /// The right-hand model and its mirror, for `--save-gltf`.
    gltf_models: Option<[mano::ManoModel; 2]>,
    full_frame: bool,
    /// The pictures of every hand: always the overlay, the turned views on request.
    views: Vec<(View, &'static str)>,
    settings: RenderSettings,
}

impl<'a> Outputs<'a> {
    fn new(args: &'a ReconstructArgs, mano_model: &'a mano::ManoModel) -> Self {
        let faces = &mano_model.faces;
        let mut views = vec![(View::Front, "front")];
        if args.side_view {
            views.push((View::Side, "side"));
        }
        if args.top_view {
            views.push((View::Top, "top"));
        }
        Self {
            out: &args.out,
            faces,
            rescale_factor: args.rescale_factor,
            save_mesh: args.save_mesh,
            gltf_models: args.save_gltf.then(|| [mano_model.clone(), mano_model.mirrored()]),
            full_frame: args.full_frame,
            views,
            settings: RenderSettings::preview(),
        }
    }

    /// The files of `job`'s hands (pushed to `files`) and its entry of the run summary.
    fn image(&self, job: &ImageJob, hands: &[HandReconstruction], files: &mut Vec<(PathBuf, Vec<u8>)>) -> anyhow::Result<ImageSummary> {
        let view_kinds: Vec<View> = self.views.iter().map(|(view, _)| *view).collect();
        let mut summary_hands = Vec::new();
        let mut meshes = Vec::new();
        for (k, hand) in hands.iter().enumerate() {
            let base = format!("{}_{k}", job.stem);
            let mut hand_files = vec![format!("{base}.json")];
            let document = HandOutput::new(&job.path, k, job.boxes[k].bbox, hand, self.rescale_factor);
            files.push((self.out.join(format!("{base}.json")), to_json_text(&document).into_bytes()));
            let mesh = hand.camera_mesh(&base, self.faces)?;
            if self.save_mesh {
                let obj = mano::geometry::obj_string(mesh.positions(), mesh.faces());
                files.push((self.out.join(format!("{base}.obj")), obj.into_bytes()));
                hand_files.push(format!("{base}.obj"));
            }
            if let Some(models) = &self.gltf_models {
                let model = &models[usize::from(!hand.crop.right)];
                let betas: Vec<f64> = hand.betas.iter().map(|&b| f64::from(b)).collect();
                let options = mano::gltf::ExportOptions { fps: 30.0, axes: mano::gltf::Axes::Camera, name: base.clone() };
                let glb = mano::gltf::to_glb(model, &betas, &[hand.gltf_frame()], &options)
                    .with_context(|| format!("{}: hand {k}: glTF export", job.path.display()))?;
                files.push((self.out.join(format!("{base}.glb")), glb));
                hand_files.push(format!("{base}.glb"));
            }
            let camera = hand.render_camera()?;
            let pictures = render::figure_views(std::slice::from_ref(&mesh), &camera, &job.image, &view_kinds, &self.settings)?;
            for ((_, name), img) in self.views.iter().zip(&pictures) {
                files.push((self.out.join(format!("{base}_{name}.png")), png_bytes(img)?));
                hand_files.push(format!("{base}_{name}.png"));
            }
            summary_hands.push(HandSummary { index: k, right: hand.crop.right, bbox: job.boxes[k].bbox, files: hand_files });
            meshes.push(mesh);
        }
        let mut image_files = Vec::new();
        if let (true, Some(first)) = (self.full_frame, hands.first()) {
            // Every hand's mesh is placed for the same full-image camera (focal and principal
            // point depend on the image only), so the first hand's camera serves them all.
            let camera = first.render_camera()?;
            let img = render::figure_views(&meshes, &camera, &job.image, &[View::Front], &self.settings)?
                .pop()
                .context("the renderer returned no picture")?;
            files.push((self.out.join(format!("{}_all.png", job.stem)), png_bytes(&img)?));
            image_files.push(format!("{}_all.png", job.stem));
        }
        Ok(ImageSummary {
            image: job.path.display().to_string(),
            width: job.image.width(),
            height: job.image.height(),
            hands: summary_hands,
            files: image_files,
        })
    }
}

/// Longest side of a figure-sheet picture, pixels: images are scaled down to it before the
/// meshes are rendered over them.
const SHEET_SIDE: u32 = 400;

/// One row of the figure sheet: input, hands found, mesh over the image, side, top (the last
/// three empty when the image has no hand).
fn sheet_row(job: &ImageJob, hands: &[HandReconstruction], faces: &[[u32; 3]]) -> anyhow::Result<Vec<Option<image::RgbaImage>>> {
    let (w, h) = job.image.dimensions();
    let scale = (SHEET_SIDE as f32 / w.max(h) as f32).min(1.0);
    let (sw, sh) = (((w as f32 * scale).round() as u32).max(1), ((h as f32 * scale).round() as u32).max(1));
    let small = image::imageops::resize(&job.image, sw, sh, image::imageops::FilterType::Triangle);
    let rgba = image::DynamicImage::ImageRgb8(small.clone()).to_rgba8();
    let mut canvas = render::draw::Canvas::from_image(&rgba)?;
    let style = render::draw::SkeletonStyle::for_size(sw.max(sh) / 2);
    for (k, hand_box) in job.boxes.iter().enumerate() {
        let [x0, y0, x1, y1] = hand_box.bbox.map(|v| v * scale);
        match job.landmarks.get(k) {
            Some(l) => {
                let points: Vec<[f32; 2]> = l.image.iter().map(|p| [p[0] as f32 * scale, p[1] as f32 * scale]).collect();
                canvas.draw_hand_skeleton(&points, &[true; 21], style)?;
            }
            None => canvas.draw_box([x0, y0], [x1, y1], [255, 200, 0], style.line_width)?,
        }
    }
    let mut row = vec![Some(rgba), Some(canvas.into_image())];
    let Some(first) = hands.first() else {
        row.extend([None, None, None]);
        return Ok(row);
    };
    let meshes = hands
        .iter()
        .enumerate()
        .map(|(k, hand)| hand.camera_mesh(&format!("{}_{k}", job.stem), faces))
        .collect::<Result<Vec<_>, _>>()?;
    // Every hand shares the image's camera; scaled with the picture.
    let c = &first.camera;
    let camera = render::Camera::new(sw, sh, c.focal * scale, c.focal * scale, c.principal[0] * scale, c.principal[1] * scale)?;
    let pictures = render::figure_views(&meshes, &camera, &small, &[View::Front, View::Side, View::Top], &RenderSettings::preview())?;
    row.extend(pictures.into_iter().map(|p| Some(image::DynamicImage::ImageRgb8(p).to_rgba8())));
    Ok(row)
}

/// The figure sheet of the run as PNG bytes.
fn sheet_png(method: Method, jobs: &[ImageJob], rows: Vec<Vec<Option<image::RgbaImage>>>) -> anyhow::Result<Vec<u8>> {
    let title = match method {
        Method::Network => "HaMeR: hands found and reconstructed",
        Method::Fit => "MediaPipe Hands landmarks, MANO fitted to them (no checkpoint)",
    };
    let found = if jobs.iter().any(|j| !j.landmarks.is_empty()) { "landmarks" } else { "boxes" };
    let mut sheet = render::Sheet::new(rows.len().max(1), 5)?
        .title(title)
        .column_headers(["input", found, "mesh", "side", "top"])
        .row_labels(jobs.iter().map(|j| j.stem.clone()))
        .cell_size(SHEET_SIDE / 4 * 3, SHEET_SIDE / 4 * 3);
    for (r, row) in rows.into_iter().enumerate() {
        for (c, cell) in row.into_iter().enumerate() {
            if let Some(cell) = cell {
                sheet.set(r, c, cell)?;
            }
        }
    }
    let img = sheet.render()?;
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).context("encoding the figure sheet")?;
    Ok(bytes.into_inner())
}

/// Writes every file (phase 4), each atomically; when one fails, those already written are
/// removed again, so a run leaves all of its outputs or none.
fn write_all(out: &std::path::Path, files: &[(PathBuf, Vec<u8>)]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = Vec::new();
    for (path, bytes) in files {
        // The sheet may live outside the output folder.
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        if let Err(err) = outfile::write(path, bytes) {
            for done in &written {
                let _ = std::fs::remove_file(done);
            }
            return Err(err.into());
        }
        written.push(path);
    }
    Ok(())
}

fn png_bytes(img: &RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .context("encoding a png")?;
    Ok(bytes.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_parse_and_reject_bad_text() {
        let k = parse_intrinsics("1000, 1010,320.5,240").unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (1000.0, 1010.0, 320.5, 240.0));
        for bad in ["1,2,3", "1,2,3,4,5", "a,b,c,d", "0,1,2,3", "1,1,nan,2"] {
            assert!(parse_intrinsics(bad).is_err(), "{bad}");
        }
    }
}
