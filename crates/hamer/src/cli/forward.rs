//! `hamer forward`: the network alone on a preprocessed batch, for parity
//! checks against the official implementation (the parity fixture's
//! `input.safetensors` → `expected.safetensors`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use hamer::checkpoint;
use hamer::model::Config;
use tch::{Kind, Tensor};


/// Run backbone + head on a preprocessed crop batch.
///
/// Reads the tensor `img` (`B x 3 x 256 x 256`, ImageNet-normalised RGB crops) from
/// `--input` and writes `backbone_features`, `global_orient`, `hand_pose`, `betas`,
/// `pred_cam` and `pred_cam_t` (float32, the keys of the official outputs) to `--out`.
/// `--config` accepts this workspace's config JSON and the parity fixture's `config.json`;
/// without it the config stored in the checkpoint is used.
#[derive(Debug, Args)]
#[command(
    after_help = "Example:\n  hamer forward --checkpoint weights.safetensors --config config.json \\\n      --input input.safetensors --out out.safetensors"
)]
pub struct ForwardArgs {
    /// Checkpoint (safetensors, official key names).
    #[arg(long, value_name = "FILE")]
    checkpoint: PathBuf,
    /// Model config (JSON); optional when the checkpoint stores one.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Input batch (safetensors with key `img`).
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Output file (safetensors), written atomically.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Runs `hamer forward`.
pub fn run(args: ForwardArgs) -> anyhow::Result<()> {
    let device = torch_env::device::parse_device(&args.device)?;
    let config: Option<Config> = args.config.as_deref().map(hamer::model::Config::from_name_or_file).transpose()?;
    let inputs = super::read_tensors(&args.input, "input batch")?;
    let img = super::tensor_named(&inputs, "img", &args.input, "the network's input is `img`")?;
    // The network needs no MANO model; the built-in hand keeps the model complete.
    let mano = mano::ManoModel::builtin(mano::Side::Right);
    let model = checkpoint::load(&args.checkpoint, config.as_ref(), &mano, device)
        .with_context(|| format!("loading {}", args.checkpoint.display()))?;
    let out = model
        .forward_network(img)
        .with_context(|| format!("running the network on {}", args.input.display()))?;
    let tensors: Vec<(&str, Tensor)> = vec![
        ("backbone_features", out.backbone_features),
        ("global_orient", out.head.global_orient),
        ("hand_pose", out.head.hand_pose),
        ("betas", out.head.betas),
        ("pred_cam", out.head.pred_cam),
        ("pred_cam_t", out.pred_cam_t),
    ];
    let tensors: Vec<(&str, Tensor)> = tensors
        .into_iter()
        .map(|(k, t)| {
            (
                k,
                t.to_device(tch::Device::Cpu)
                    .to_kind(Kind::Float)
                    .contiguous(),
            )
        })
        .collect();
    super::write_tensors(&args.out, &tensors)?;
    Ok(())
}
