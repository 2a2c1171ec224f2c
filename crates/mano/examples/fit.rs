//! Fits MANO (or the built-in hand) to keypoints from a JSON file: the counterpart of the `pose`
//! example, and its output is `pose`'s parameter format.
//!
//! ```text
//! cargo run --release -p mano --example fit -- --model <PATH|builtin> [--left] [--sequence] --keypoints kp.json --out params.json
//! ```
//!
//! `kp.json` is an array of objects, each either
//! * `{"keypoints_3d": 21x[3]}` (metres), or
//! * `{"keypoints_2d": 21x[2], "camera": {"fx", "fy", "cx", "cy"}}` (pixels),
//!
//! in OpenPose order, with an optional `"confidence"` of 21 numbers >= 0. A keypoint written as
//! `null` is missing (left out of the fit).
//!
//! `params.json` is an array of `pose`-style objects, one per entry: `global_orient` ([3]
//! axis-angle), `hand_pose` ([45] axis-angle), `betas` ([10]), `transl` ([3] metres),
//! `flat_hand_mean` (true), plus `error_mm` (3D entries: mean keypoint error in millimetres) or
//! `error_px` (2D entries: mean reprojection error in pixels). Drop the error key before feeding
//! the file to `pose`, which accepts only its own keys. Entries are fitted independently in
//! parallel, or with `--sequence` in order, each warm-started from the previous one (video).
//! Errors name the entry and the key; the output is written to a temporary file and renamed,
//! so nothing partial is left behind.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Parser;
use mano::fit::{FitOptions, FitResult, Fitter, PinholeCamera, Target, Target2d, Target3d};
use mano::{ManoModel, NUM_KEYPOINTS};
use serde_json::{json, Map, Value};

/// Fit a MANO hand model to 3D or 2D keypoints.
#[derive(Parser)]
#[command(
    after_help = "Example:\n  fit --model builtin --keypoints kp.json --out params.json\n  fit --model MANO_RIGHT.pkl --sequence --keypoints video_kp.json --out params.json"
)]
struct Args {
    /// A MANO model file (.pkl or .npz) or `builtin` for the built-in synthetic hand.
    #[arg(long)]
    model: String,
    /// Left hand: the built-in left hand, or declare the model file a left-hand model.
    #[arg(long)]
    left: bool,
    /// JSON array of keypoint entries.
    #[arg(long)]
    keypoints: PathBuf,
    /// Where to write the JSON array of fitted parameters.
    #[arg(long)]
    out: PathBuf,
    /// Treat the entries as consecutive frames: warm-start each fit from the previous one.
    #[arg(long)]
    sequence: bool,
}

const KEYS: [&str; 4] = ["keypoints_3d", "keypoints_2d", "camera", "confidence"];
const CAMERA_KEYS: [&str; 4] = ["fx", "fy", "cx", "cy"];

/// 21 points of `D` coordinates; `null` points are missing (mask off).
fn points<const D: usize>(
    v: &Value,
    what: &str,
) -> anyhow::Result<([[f64; D]; NUM_KEYPOINTS], [bool; NUM_KEYPOINTS])> {
    let list = v
        .as_array()
        .with_context(|| format!("{what}: expected an array of {NUM_KEYPOINTS} points"))?;
    if list.len() != NUM_KEYPOINTS {
        bail!("{what}: {} points, expected {NUM_KEYPOINTS}", list.len());
    }
    let mut out = [[f64::NAN; D]; NUM_KEYPOINTS];
    let mut mask = [true; NUM_KEYPOINTS];
    for (i, p) in list.iter().enumerate() {
        if p.is_null() {
            mask[i] = false;
            continue;
        }
        let coords = p
            .as_array()
            .with_context(|| format!("{what}[{i}]: expected [{D}] numbers or null"))?;
        if coords.len() != D {
            bail!("{what}[{i}]: {} numbers, expected {D}", coords.len());
        }
        for (k, c) in coords.iter().enumerate() {
            out[i][k] = c
                .as_f64()
                .with_context(|| format!("{what}[{i}][{k}]: not a number: {c}"))?;
        }
    }
    Ok((out, mask))
}

fn parse_entry(i: usize, v: &Value) -> anyhow::Result<Target> {
    let obj = v
        .as_object()
        .with_context(|| format!("keypoints[{i}] must be an object"))?;
    if let Some(k) = obj.keys().find(|k| !KEYS.contains(&k.as_str())) {
        bail!("keypoints[{i}]: unknown key `{k}` (expected one of {KEYS:?})");
    }
    let key = |k: &str| format!("keypoints[{i}].{k}");
    let confidence = match obj.get("confidence") {
        None => [1.0; NUM_KEYPOINTS],
        Some(c) => {
            let list = c.as_array().with_context(|| {
                format!("{}: expected {NUM_KEYPOINTS} numbers", key("confidence"))
            })?;
            if list.len() != NUM_KEYPOINTS {
                bail!(
                    "{}: {} numbers, expected {NUM_KEYPOINTS}",
                    key("confidence"),
                    list.len()
                );
            }
            let mut out = [0.0; NUM_KEYPOINTS];
            for (k, x) in list.iter().enumerate() {
                out[k] = x
                    .as_f64()
                    .with_context(|| format!("{}[{k}]: not a number: {x}", key("confidence")))?;
            }
            out
        }
    };
    match (obj.get("keypoints_3d"), obj.get("keypoints_2d")) {
        (Some(_), Some(_)) => {
            bail!("keypoints[{i}]: both `keypoints_3d` and `keypoints_2d`; give one")
        }
        (None, None) => bail!("keypoints[{i}]: missing `keypoints_3d` or `keypoints_2d`"),
        (Some(k3), None) => {
            if obj.contains_key("camera") {
                bail!("{}: only 2D entries take a camera", key("camera"));
            }
            let (kp, mask) = points::<3>(k3, &key("keypoints_3d"))?;
            Ok(Target3d::new(kp)
                .with_confidence(confidence)
                .with_mask(mask)
                .into())
        }
        (None, Some(k2)) => {
            let (kp, mask) = points::<2>(k2, &key("keypoints_2d"))?;
            let cam = obj
                .get("camera")
                .with_context(|| format!("{}: missing (2D entries need one)", key("camera")))?;
            let cam = cam.as_object().with_context(|| {
                format!("{}: expected an object {{fx, fy, cx, cy}}", key("camera"))
            })?;
            if let Some(k) = cam.keys().find(|k| !CAMERA_KEYS.contains(&k.as_str())) {
                bail!(
                    "{}: unknown key `{k}` (expected {CAMERA_KEYS:?})",
                    key("camera")
                );
            }
            let field = |name: &str| -> anyhow::Result<f64> {
                cam.get(name)
                    .with_context(|| format!("{}.{name}: missing", key("camera")))?
                    .as_f64()
                    .with_context(|| format!("{}.{name}: not a number", key("camera")))
            };
            let camera = PinholeCamera {
                fx: field("fx")?,
                fy: field("fy")?,
                cx: field("cx")?,
                cy: field("cy")?,
            };
            Ok(Target2d::new(kp, camera)
                .with_confidence(confidence)
                .with_mask(mask)
                .into())
        }
    }
}

fn output(target: &Target, fit: &FitResult) -> Value {
    let p = &fit.params;
    let mut obj = Map::new();
    obj.insert("global_orient".into(), json!(p.global_orient));
    obj.insert("hand_pose".into(), json!(p.hand_pose.as_slice()));
    obj.insert("betas".into(), json!(p.betas));
    obj.insert("transl".into(), json!(p.transl));
    obj.insert("flat_hand_mean".into(), json!(true));
    match target {
        Target::Keypoints3d(_) => obj.insert("error_mm".into(), json!(fit.mean_error * 1000.0)),
        Target::Keypoints2d(_) => obj.insert("error_px".into(), json!(fit.mean_error)),
    };
    Value::Object(obj)
}

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let model = ManoModel::from_arg(&args.model, args.left)?;
    let path = args.keypoints.display();
    let text =
        std::fs::read_to_string(&args.keypoints).with_context(|| format!("cannot read {path}"))?;
    let entries: Value =
        serde_json::from_str(&text).with_context(|| format!("{path}: invalid JSON"))?;
    let list = entries
        .as_array()
        .with_context(|| format!("{path}: expected a JSON array of objects"))?;
    let targets = list
        .iter()
        .enumerate()
        .map(|(i, v)| parse_entry(i, v))
        .collect::<anyhow::Result<Vec<_>>>()
        .with_context(|| format!("{path}"))?;

    // 3D and 2D entries use their own presets; a sequence mixing them warm-starts across both.
    let fit3 = Fitter::new(&model, FitOptions::for_3d())?;
    let fit2 = Fitter::new(&model, FitOptions::for_2d())?;
    let fitter_for = |t: &Target| {
        if matches!(t, Target::Keypoints3d(_)) {
            &fit3
        } else {
            &fit2
        }
    };
    let fits: Vec<_> = if args.sequence {
        let mut previous = None;
        targets
            .iter()
            .map(|t| {
                let r = fitter_for(t).fit(t, previous.as_ref());
                if let Ok(f) = &r {
                    previous = Some(f.params);
                }
                r
            })
            .collect()
    } else {
        use rayon::prelude::*;
        targets
            .par_iter()
            .map(|t| fitter_for(t).fit(t, None))
            .collect()
    };
    let mut results = Vec::with_capacity(fits.len());
    for (i, (t, fit)) in targets.iter().zip(fits).enumerate() {
        let fit = fit.with_context(|| format!("{path}: keypoints[{i}]"))?;
        results.push(output(t, &fit));
    }
    let bytes = serde_json::to_vec(&Value::Array(results))?;
    outfile::write(&args.out, &bytes)?;
    Ok(())
}
