//! Exports MANO (or the built-in hand) posed by a JSON parameter file as a rigged, animated
//! glTF 2.0 binary (`.glb`): skeleton, skin, pose correctives as morph targets, one keyframe
//! per entry (see `mano::gltf`).
//!
//! ```text
//! cargo run --release -p mano --example gltf -- --model <PATH|builtin> [--left] --params params.json [--fps 30] [--axes model|camera] --out hand.glb
//! ```
//!
//! `params.json` is the `pose` example's parameter file (`mano::params`), one entry per frame;
//! the entries must share their betas (one rest shape per file). Nothing is written on error.

use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use mano::gltf::{self, Axes, ExportOptions};
use mano::{ManoLayer, ManoModel};

#[derive(Clone, Copy, ValueEnum)]
enum AxesArg {
    /// MANO's own axes.
    Model,
    /// A camera frame (x right, y down, z forward), turned into glTF's +Y up.
    Camera,
}

/// Export a posed MANO hand as an animated glTF 2.0 file.
#[derive(Parser)]
#[command(after_help = "Example:\n  gltf --model builtin --params params.json --fps 30 --out hand.glb\n  gltf --model MANO_LEFT.pkl --left --params frames.json --out left.glb")]
struct Args {
    /// A MANO model file (.pkl or .npz) or `builtin` for the built-in synthetic hand.
    #[arg(long)]
    model: String,
    /// Left hand: the built-in left hand, or declare the model file a left-hand model.
    #[arg(long)]
    left: bool,
    /// JSON array of parameter objects, one per frame.
    #[arg(long)]
    params: PathBuf,
    /// Frames per second of the animation.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// The axes the parameters are expressed in.
    #[arg(long, value_enum, default_value = "model")]
    axes: AxesArg,
    /// Where to write the `.glb` file.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    errline::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let model = ManoModel::from_arg(&args.model, args.left)?;
    let layer = ManoLayer::<f64>::new(&model)?;
    let entries = mano::params::load(&args.params)?;
    let (betas, frames) = gltf::frames_from_params(&layer, &entries).map_err(|e| anyhow::anyhow!("{}: {e}", args.params.display()))?;
    let axes = match args.axes {
        AxesArg::Model => Axes::Model,
        AxesArg::Camera => Axes::Camera,
    };
    let name = args.out.file_stem().map_or_else(|| "hand".to_string(), |s| s.to_string_lossy().into_owned());
    gltf::write_glb(&args.out, &model, &betas, &frames, &ExportOptions { fps: args.fps, axes, name })?;
    eprintln!("wrote {} ({} frame{})", args.out.display(), frames.len(), if frames.len() == 1 { "" } else { "s" });
    Ok(())
}
