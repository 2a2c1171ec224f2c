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
    /// Train every cell with N seeds (the preset's seed + 0 .. N-1) and report each row's
    /// mean and 95 % interval over seeds beside the first seed's tables.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    seeds: u32,
    /// Place the cells' processes on these devices, one cell per device at a time (e.g.
    /// cuda:0,cuda:1,cuda:2,cuda:3; cpu entries run cells side by side on the CPU).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    devices: Vec<String>,
    /// Where the cells run: local (this machine, the default) or slurm (write
    /// OUT/ablate.sbatch, one array task per cell and seed, and stop; the array's first
    /// task submits the job that collects the report).
    #[arg(long, value_enum, default_value_t = Launcher::Local)]
    launcher: Launcher,
    /// Only make the datasets and the backbones' starting weights every cell re-uses.
    #[arg(long, conflicts_with_all = ["pretrain_only", "cell"])]
    prepare_only: bool,
    /// Internal: train and score only this cell (0-based), as the grid's child process.
    #[arg(long, hide = true)]
    cell: Option<usize>,
    /// Internal, with --cell: libtorch threads of the cell's process.
    #[arg(long, hide = true, requires = "cell", default_value_t = 1)]
    threads: usize,
    /// With --cell: its seed index (0-based).
    #[arg(long, requires = "cell", default_value_t = 0)]
    seed: usize,
}

/// Where the cells run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Launcher {
    Local,
    Slurm,
}

fn main() -> ExitCode {
    errline::exit_code(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let preset = ablate::preset::Preset::load(&args.preset)?;
    // A Slurm script is written where the cluster's devices may not be (a login node): its
    // --device is checked by the tasks that use it.
    let slurm = args.launcher == Launcher::Slurm;
    let device = if slurm { tch::Device::Cpu } else { torch_env::device::parse_device(&args.device).with_context(|| format!("--device {}", args.device))? };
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
    anyhow::ensure!(!slurm || args.devices.is_empty(), "--devices places cells on this machine's devices; with --launcher slurm each task gets its own from Slurm");
    let devices = args.devices.iter().map(|d| torch_env::device::parse_device(d).with_context(|| format!("--devices: {d}"))).collect::<Result<Vec<_>>>()?;
    let opts = ablate::grid::Options { preset, out: out.clone(), resume: args.resume, device, progress: !args.quiet, commit, preset_source: args.preset.clone(), stop: None, real, seeds: args.seeds as usize, devices };
    if let Some(k) = args.cell {
        return ablate::grid::run_cell(&opts, k, args.seed, args.threads);
    }
    if args.prepare_only {
        return ablate::grid::prepare(&opts);
    }
    if slurm {
        let script = ablate::grid::write_slurm_script(&opts, &args.device)?;
        println!("wrote {} ({} tasks: 4 cells x {} seeds)", script.display(), 4 * opts.seeds, opts.seeds);
        println!("submit it with: sbatch {}", script.display());
        println!("the report is written by the job its first task submits; or run this command again with --launcher local --resume once every task has finished");
        return Ok(());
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
