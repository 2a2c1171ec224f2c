//! `ablate`: the data/model ablation grid. Run it as `cargo xtask ablate`,
//! which sets up libtorch first and builds this program in release mode.
//!
//! A failed run prints one line, `error: <what>: <cause>: ...`, and exits with code 1
//! (clap's usage errors exit with 2); backtraces are for panics only.
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Parser;

/// The paper's Table 5 (backbone x data scale) on the synthetic hand world, or on
/// HaMeR's released training data with `--data`.
///
/// Example: `cargo xtask ablate --preset smoke --out /tmp/ablate`
#[derive(Parser, Debug)]
#[command(name = "ablate", version)]
struct Args {
    /// smoke (seconds), cpu (14 to 30 minutes on 2 cores, by the CPU) or paper (GPU), or a preset .toml file.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Output folder (default: target/ablate/<preset>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip finished cells and continue interrupted ones from their last checkpoint.
    #[arg(long)]
    resume: bool,
    /// cpu or cuda.
    #[arg(long, default_value = "cpu")]
    device: String,
    /// No progress bars (logs only).
    #[arg(long)]
    quiet: bool,
    /// Only run the preset's backbone pretraining (ignoring its shipped weights) and
    /// write OUT/pretrained/{resnet,vit}.{safetensors,json}, the files a preset ships.
    #[arg(long)]
    pretrain_only: bool,
    /// With --pretrain-only: only this backbone family (resnet or vit).
    #[arg(long, requires = "pretrain_only", value_enum)]
    family: Option<ablate::grid::Family>,
    /// Train the cells on HaMeR's released training data instead of the synthetic world:
    /// ROOT is the unpacked `hamer_training_data/` (its `dataset_tars/` streamed as the
    /// paper's `mix_all`; the base design sees `small_fraction` of each dataset's samples),
    /// or `ROOT,MIX.toml` for a mixture of your own. Meant for `--preset paper` on GPUs.
    #[arg(long, value_name = "ROOT[,MIX.toml]")]
    data: Option<String>,
    /// With --data: the ViT cells' starting backbone, ViTPose-H as `cargo xtask
    /// convert-vitpose` writes it (HaMeR's `vitpose_backbone.pth`); without it they train
    /// from scratch.
    #[arg(long, value_name = "FILE", requires = "data")]
    vitpose: Option<PathBuf>,
    /// With --data: the ResNet cells' starting backbone (safetensors with `backbone.*`
    /// tensors, e.g. ImageNet ResNet-50 weights converted to the model's names).
    #[arg(long, value_name = "FILE", requires = "data")]
    resnet_init: Option<PathBuf>,
    /// Internal: train and score only this cell (0-based), as the grid's child process.
    #[arg(long, hide = true)]
    cell: Option<usize>,
    /// Internal, with --cell: libtorch threads of the cell's process.
    #[arg(long, hide = true, requires = "cell", default_value_t = 1)]
    threads: usize,
}

fn main() -> ExitCode {
    errline::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let preset = ablate::preset::Preset::load(&args.preset)?;
    let device = torch_env::device::parse_device(&args.device).with_context(|| format!("--device {}", args.device))?;
    // Before any tensor work: libtorch's libraries read the pin once (torch_env::cpu).
    if let (Some(pin), tch::Device::Cpu) = (preset.cpu_isa, device) {
        pin.apply(&torch_env::cpu::CpuInfo::current()).with_context(|| format!("preset {}", preset.name))?;
    }
    let root = std::env::var_os("HAMER_PROJECT_ROOT").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
    let out = args.out.unwrap_or_else(|| root.join("target").join("ablate").join(&preset.name));
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(&root)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    let real = match &args.data {
        Some(spec) => Some(ablate::grid::RealData::new(spec, args.vitpose.clone(), args.resnet_init.clone()).with_context(|| format!("--data {spec}"))?),
        None => {
            if args.cell.is_none() && !args.pretrain_only {
                eprintln!("[ablate] training on the synthetic hand world (give --data ROOT for HaMeR's released training data)");
            }
            None
        }
    };
    if let Some(r) = &real {
        eprintln!("[ablate] training on HaMeR's data: {}", r.mixture.describe());
    }
    let opts = ablate::grid::Options { preset, out: out.clone(), resume: args.resume, device, progress: !args.quiet, commit, preset_source: args.preset.clone(), stop: None, real };
    if let Some(k) = args.cell {
        return ablate::grid::run_cell(&opts, k, args.threads);
    }
    if args.pretrain_only {
        for path in ablate::grid::pretrain_only(&opts, args.family)? {
            println!("{}", path.display());
        }
        return Ok(());
    }
    let report = ablate::grid::run(&opts)?;
    println!("{}", report.markdown());
    println!("outputs in {}", out.display());
    Ok(())
}
