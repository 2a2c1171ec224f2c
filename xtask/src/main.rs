//! Project tasks, run as `cargo xtask <task>` (the alias lives in `.cargo/config.toml`).
//!
//! One file per task, plain argument parsing and few dependencies, so that the
//! task runner builds in seconds and never needs libtorch itself:
//!
//! - `setup`: creates the project venv with PyPI's `torch==2.13.0` (the libtorch
//!   that `tch 0.26` expects) and links it where `.cargo/config.toml` looks, then
//!   installs MediaPipe's hand models (`models.rs`) for `hamer detect` and the npm
//!   packages of the glTF tests (`node.rs`).
//! - `test`: `setup` when needed, then the whole workspace's tests.
//! - `ablate`: the paper's data/model ablation grid (`setup` when needed).
//! - `bench-detect` (`bench_detect.rs`): the hand detector against the `mediapipe` package.
//! - `eval-paper` (`eval_paper.rs`): the paper's Tables 1-3 for a checkpoint on HaMeR's
//!   evaluation files, through `hamer evaluate`, with the paper's HaMeR numbers beside ours.
//! - `convert-vitpose` (`convert.rs`): HaMeR's ViTPose-H starting backbone to a
//!   `backbone_init` file.
//! - `convert-checkpoint` (`convert.rs`): an official HaMeR release to this workspace's
//!   checkpoint format.
//!
//! `shell.rs` holds what every task needs: the repository root and running a command.
//!
//! ```text
//! cargo xtask setup
//! cargo xtask test [-- <extra cargo test args>]
//! ```
//!
//! A failed task prints one line, `error: <what>: <cause>: ...`, and exits with code 1.
mod ablate;
mod bench_detect;
mod convert;
mod eval_paper;
mod gloo;
mod models;
mod node;
mod setup;
mod shell;
mod test;

use std::process::ExitCode;

use anyhow::{bail, Result};

const USAGE: &str = "\
usage: cargo xtask <task> [args]

tasks:
  setup             create .venv with torch==2.13.0 (libtorch for tch) and link it for cargo;
                    install MediaPipe's hand models (from PyPI's mediapipe==0.10.21 wheel)
                    and the glTF tests' npm packages (gltf-validator, three; npm ci)
  test [-- ARGS]    run setup if needed, then `cargo test --workspace [ARGS]`
  ablate [ARGS]     run the data/model ablation grid (see `cargo xtask ablate --help`)
  bench-detect [--runs N] [--images DIR]
                    time hand detection + landmark fit against the mediapipe Python package
  eval-paper --checkpoint FILE --data hamer_evaluation_data/ --images NAME=DIR ... --out DIR
                    the paper's Tables 1-3 (FreiHAND, HO3Dv2, HInt) for a checkpoint, beside
                    the paper's HaMeR numbers (see `cargo xtask eval-paper --help`)
  convert-checkpoint --ckpt hamer.ckpt --config model_config.yaml --out DIR
  convert-vitpose --pth vitpose_backbone.pth --out vitpose_backbone.safetensors
                    official HaMeR release -> safetensors checkpoint + config.json
";

fn main() -> ExitCode {
    errline::exit_code(run())
}

fn run() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let task = args.next();
    let rest: Vec<String> = args.collect();
    match task.as_deref() {
        Some("setup") => {
            no_args("setup", &rest)?;
            setup::run(setup::Mode::Always).map(|env| {
                eprintln!("xtask: libtorch ready at {}", env.libtorch.display());
                eprintln!("xtask: hand models ready in {}", env.models.display());
            })
        }
        Some("test") => test::run(&rest),
        Some("ablate") => ablate::run(&rest),
        Some("bench-detect") => bench_detect::run(&rest),
        Some("eval-paper") => eval_paper::run(&rest),
        Some("convert-checkpoint") => convert::run(&rest),
        Some("convert-vitpose") => convert::run_vitpose(&rest),
        Some("-h" | "--help" | "help") | None => {
            print!("{USAGE}");
            Ok(())
        }
        Some(other) => bail!("unknown task `{other}`\n\n{USAGE}"),
    }
}

fn no_args(task: &str, rest: &[String]) -> Result<()> {
    if let Some(arg) = rest.first() {
        bail!("`cargo xtask {task}` takes no arguments, got `{arg}`");
    }
    Ok(())
}
