//! Poses MANO (or the built-in hand) from a JSON parameter file: the contract other tools use.
//!
//! ```text
//! cargo run --release -p mano --example pose -- --model <PATH|builtin> [--left] --params params.json --out out.json
//! ```
//!
//! `params.json` is an array of objects with the keys
//! * `global_orient`: `[3]` axis-angle or `[3][3]` rotation matrix (required);
//! * `hand_pose`: `[45]` axis-angle, `[15][3][3]` matrices, or `{"pca": [k numbers]}` (required);
//! * `betas`: up to 10 numbers (default: zeros);
//! * `transl`: `[3]` metres (default: zeros);
//! * `flat_hand_mean`: bool (default true; false adds `hands_mean` to axis-angle / PCA poses).
//!
//! (`mano::params` reads it.) `out.json` is an array of `{"vertices": 778x[3], "joints":
//! 21x[3], "joints_mano": 16x[3]}` in metres, `joints` in OpenPose order. Unknown keys and
//! wrong lengths are errors naming the entry and the key; the output is written to a temporary
//! file and renamed.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use mano::{ManoLayer, ManoModel, ManoOutput};
use serde_json::{json, Value};

/// Pose a MANO hand model from JSON parameters.
#[derive(Parser)]
#[command(after_help = "Example:\n  pose --model builtin --params params.json --out out.json\n  pose --model MANO_RIGHT.pkl --params params.json --out out.json")]
struct Args {
    /// A MANO model file (.pkl or .npz) or `builtin` for the built-in synthetic hand.
    #[arg(long)]
    model: String,
    /// Left hand: the built-in left hand, or declare the model file a left-hand model.
    #[arg(long)]
    left: bool,
    /// JSON array of parameter objects.
    #[arg(long)]
    params: PathBuf,
    /// Where to write the JSON array of results.
    #[arg(long)]
    out: PathBuf,
}

fn rows(v: &[f64], n: usize) -> Value {
    Value::Array(v.chunks(3).take(n).map(|p| json!([p[0], p[1], p[2]])).collect())
}

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let model = ManoModel::from_arg(&args.model, args.left)?;
    let layer = ManoLayer::<f64>::new(&model)?;
    let entries = mano::params::load(&args.params)?;
    let mut out = ManoOutput::new();
    let mut results = Vec::with_capacity(entries.len());
    for (i, e) in entries.iter().enumerate() {
        layer.forward(&e.input(), &mut out).with_context(|| format!("params[{i}]"))?;
        results.push(json!({
            "vertices": rows(&out.vertices, mano::NUM_VERTS),
            "joints": rows(&out.keypoints, mano::NUM_KEYPOINTS),
            "joints_mano": rows(&out.joints, mano::NUM_JOINTS),
        }));
    }
    let bytes = serde_json::to_vec(&Value::Array(results))?;
    outfile::write(&args.out, &bytes)?;
    Ok(())
}
