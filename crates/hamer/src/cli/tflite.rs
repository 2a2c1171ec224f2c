//! `hamer tflite`: one TFLite model run on tensors from a safetensors file, for parity
//! checks of the `detect` crate's executor against the official LiteRT interpreter.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use detect::tflite::{Interpreter, Model};
use tch::{Device, Tensor};

/// Run a TFLite model (float graphs: MediaPipe's palm detector and hand landmark model).
///
/// Reads each model input from `--input` by its TFLite tensor name (NHWC float32, e.g.
/// `input_1` of shape 1 x 192 x 192 x 3; a leading 1 may be any batch size) and writes
/// every model output under its TFLite tensor name (`Identity`, `Identity_1`, ...) to
/// `--out`.
#[derive(Debug, Args)]
#[command(
    after_help = "Example:\n  hamer tflite --model palm_detection_full.tflite --input image.safetensors --out raw.safetensors"
)]
pub struct TfliteArgs {
    /// The model (.tflite).
    #[arg(long, value_name = "FILE")]
    model: PathBuf,
    /// Input tensors (safetensors, keyed by the model's input names).
    #[arg(long, value_name = "FILE")]
    input: PathBuf,
    /// Output file (safetensors), written atomically.
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// Device: cpu, cuda or cuda:N.
    #[arg(long, default_value = "cpu")]
    device: String,
}

/// Runs `hamer tflite`.
pub fn run(args: TfliteArgs) -> anyhow::Result<()> {
    let device = torch_env::device::parse_device(&args.device)?;
    let model = Model::read(&args.model)?;
    let net = Interpreter::new(&model, device).with_context(|| format!("preparing {}", args.model.display()))?;
    let tensors = super::read_tensors(&args.input, "input tensors")?;
    let input_names: Vec<&str> = model.inputs().iter().map(|t| t.name.as_str()).collect();
    let expected = format!("the model's inputs: {}", input_names.join(", "));
    let inputs = input_names
        .iter()
        .map(|&name| Ok((name, super::tensor_named(&tensors, name, &args.input, &expected)?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let outputs = net
        .run(&inputs)
        .with_context(|| format!("running {} on {}", args.model.display(), args.input.display()))?;
    let outputs = outputs
        .into_iter()
        .map(|(name, t)| {
            let t = t.f_to_device(Device::Cpu).map_err(|e| anyhow::anyhow!("copying output `{name}` to the CPU: {}", e.to_string().lines().next().unwrap_or_default()))?;
            Ok((name, t))
        })
        .collect::<anyhow::Result<Vec<(String, Tensor)>>>()?;
    super::write_tensors(&args.out, &outputs)?;
    Ok(())
}
