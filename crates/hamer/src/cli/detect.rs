//! `hamer detect`: hands in images with MediaPipe's palm detector and hand landmark model
//! (crates/detect), written as a boxes file that `hamer reconstruct --boxes` reads.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use data::boxes::HandBox;
use data::preprocess::load_rgb;
use detect::hands::Hand;
use serde_json::{json, Map, Value};

use super::image_paths;

/// Find hands in images: MediaPipe Hands (static-image mode) on the models of PyPI's
/// mediapipe==0.10.21 wheel, which `cargo xtask setup` installs.
///
/// Writes one JSON object keyed by image file name; each value is the list of that image's
/// hands (empty when there is none): `{"bbox": [x0, y0, x1, y1], "right": bool, "score",
/// "handedness_score", "keypoints_2d": 21 x [x, y], "world_keypoints": 21 x [x, y, z]}`.
/// `bbox` is the extent of the 21 keypoints and `keypoints_2d` are image pixels, in
/// OpenPose's hand order; `right` is the person's side (MediaPipe's label assumes a mirrored
/// image); `score` is the hand presence score, `handedness_score` the probability of that
/// side; `world_keypoints` are metres around the hand's centre. The file is a valid
/// `hamer reconstruct --boxes` file. It is written only when every image was read.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hamer detect --images photos/ --out detections.json\n  hamer detect --images a.jpg b.png --max-hands 4 --min-score 0.6 --out det.json\n  hamer reconstruct --checkpoint hamer.safetensors --images photos/ --boxes detections.json --out out/\n  hamer reconstruct --images photos/ --boxes detections.json --out out/   # fits the landmarks, no checkpoint"
)]
pub struct DetectArgs {
    /// Image files, or one folder (its .png/.jpg/.jpeg files, sorted by name).
    #[arg(long, value_name = "FILES|DIR", num_args = 1.., required = true)]
    images: Vec<PathBuf>,
    /// Where to write the detections (JSON); written atomically, untouched on error.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    #[command(flatten)]
    detector: super::DetectorArgs,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Runs `hamer detect`.
pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    let opts = args.detector.options()?;
    let paths = image_paths(&args.images)?;
    // Hands are keyed by file name, as in a boxes file: two images of one name would collide.
    let mut names = BTreeMap::new();
    for path in &paths {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some(other) = names.insert(name.clone(), path.clone()) {
            bail!("images {} and {} share the file name {name:?}; their detections would collide", other.display(), path.display());
        }
    }
    let device = torch_env::device::parse_device(&args.device)?;
    let detector = args.detector.detector(device)?;

    let mut out = Map::new();
    let mut total = 0;
    for (name, path) in &names {
        let image = load_rgb(path)?;
        let hands = detector.detect(&image, &opts).with_context(|| format!("detecting hands in {}", path.display()))?;
        let mut list = Vec::with_capacity(hands.len());
        for (k, hand) in hands.iter().enumerate() {
            // Every entry must read back as a box; a hand whose keypoints span no area (or are
            // not finite) cannot be one, so it is left out rather than written unreadable.
            match HandBox::new(hand.bbox, hand.right) {
                Ok(_) => list.push(hand_json(hand)),
                Err(e) => eprintln!("{name}: hand {k} left out: {e}"),
            }
        }
        total += list.len();
        out.insert(name.clone(), Value::Array(list));
    }
    let mut text = serde_json::to_string_pretty(&Value::Object(out))?;
    text.push('\n');
    outfile::write(&args.out, text)?;
    eprintln!("{total} hands in {} images written to {}", names.len(), args.out.display());
    Ok(())
}

/// One hand as a detections-file entry.
fn hand_json(hand: &Hand) -> Value {
    json!({
        "bbox": hand.bbox,
        "right": hand.right,
        "score": hand.score,
        "handedness_score": hand.handedness_score,
        "keypoints_2d": hand.keypoints_2d,
        "world_keypoints": hand.world_keypoints,
    })
}
