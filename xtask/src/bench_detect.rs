//! `cargo xtask bench-detect [--runs N] [--images DIR]`: MediaPipe Hands on the project's
//! TFLite executor against the official `mediapipe` Python package, in one run, on the same
//! photos (default: the five of `tests/fixtures/images`).
//!
//! Installs `mediapipe==0.10.21` (the wheel the hand models come from) into a venv of its own
//! under `target/bench-detect/venv` (the project venv stays torch-only), runs
//! `crates/detect/bench/mediapipe_hands.py`, then `hamer bench --mode detect --reference` in
//! release mode, which prints both sides and the ratio.
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::setup;
use crate::shell::{cargo, project_root, run_echo};

/// The mediapipe release whose models `crates/detect` runs.
const MEDIAPIPE: &str = "mediapipe==0.10.21";

pub fn run(args: &[String]) -> Result<()> {
    let mut runs = "10".to_string();
    let root = project_root();
    let mut images = root.join("tests").join("fixtures").join("images");
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--runs" => runs = it.next().context("--runs needs a number")?.clone(),
            "--images" => images = it.next().context("--images needs a folder")?.into(),
            other => bail!("`cargo xtask bench-detect` takes --runs N and --images DIR, got `{other}`"),
        }
    }
    if !runs.parse::<usize>().is_ok_and(|n| n > 0) {
        bail!("--runs must be a positive number, got `{runs}`");
    }
    let env = setup::run(setup::Mode::IfNeeded)?;
    let out = root.join("target").join("bench-detect");
    let venv = out.join("venv");
    let python = venv.join("bin").join("python");
    let have = Command::new(&python)
        .args(["-c", "import mediapipe; assert mediapipe.__version__ == '0.10.21'"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        run_echo(Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
        run_echo(Command::new(&python).args(["-m", "pip", "install", "--disable-pip-version-check", "--progress-bar", "off", MEDIAPIPE]))
            .context("pip could not install the mediapipe package (is PyPI reachable?)")?;
    }
    let mut files: Vec<_> = std::fs::read_dir(&images)
        .with_context(|| format!("listing {}", images.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| matches!(e.to_ascii_lowercase().to_str(), Some("jpg" | "jpeg" | "png"))))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("{} holds no .jpg/.jpeg/.png images", images.display());
    }
    let reference = out.join("mediapipe.json");
    run_echo(
        Command::new(&python)
            .arg(root.join("crates/detect/bench/mediapipe_hands.py"))
            .arg("--images")
            .args(&files)
            .args(["--runs", &runs, "--json"])
            .arg(&reference),
    )?;
    let mut cmd = cargo();
    cmd.current_dir(&root)
        .args(["run", "--release", "--quiet", "-p", "hamer", "--", "bench", "--mode", "detect", "--runs", &runs, "--models"])
        .arg(&env.models)
        .arg("--reference")
        .arg(&reference)
        .arg("--json")
        .arg(out.join("hamer.json"))
        .arg("--images")
        .args(&files);
    run_echo(&mut cmd)
}
