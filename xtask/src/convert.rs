//! `cargo xtask convert-checkpoint`: an official HaMeR release (`hamer.ckpt`
//! Lightning checkpoint + `model_config.yaml`) to this workspace's checkpoint
//! (`OUT/hamer.safetensors` with the config in its metadata, and `OUT/config.json`),
//! by `xtask/scripts/convert_checkpoint.py` in the project venv (torch, safetensors,
//! pyyaml; `setup` runs first when needed).
use std::path::PathBuf;
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::setup;
use crate::shell::{project_root, run_echo};

const USAGE: &str =
    "usage: cargo xtask convert-checkpoint --ckpt hamer.ckpt --config model_config.yaml --out DIR";

pub fn run(args: &[String]) -> Result<()> {
    let (mut ckpt, mut config, mut out) = (None, None, None);
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let slot = match flag.as_str() {
            "--ckpt" => &mut ckpt,
            "--config" => &mut config,
            "--out" => &mut out,
            "-h" | "--help" => {
                println!("{USAGE}");
                return Ok(());
            }
            other => bail!("unknown argument `{other}`\n{USAGE}"),
        };
        let value = it
            .next()
            .with_context(|| format!("{flag} needs a value\n{USAGE}"))?;
        *slot = Some(PathBuf::from(value));
    }
    let (Some(ckpt), Some(config), Some(out)) = (ckpt, config, out) else {
        bail!("--ckpt, --config and --out are required\n{USAGE}");
    };
    for (what, path) in [("checkpoint", &ckpt), ("config", &config)] {
        if !path.is_file() {
            bail!("{what} {} does not exist", path.display());
        }
    }
    let (venv, _) = setup::torch(setup::Mode::IfNeeded)?;
    let python = venv.join("bin").join("python");
    let script = project_root().join("xtask/scripts/convert_checkpoint.py");
    run_echo(
        Command::new(python)
            .arg(script)
            .arg("--ckpt")
            .arg(&ckpt)
            .arg("--config")
            .arg(&config)
            .arg("--out")
            .arg(&out),
    )
}

const VITPOSE_USAGE: &str = "usage: cargo xtask convert-vitpose --pth vitpose_backbone.pth --out vitpose_backbone.safetensors";

/// `cargo xtask convert-vitpose`: HaMeR's `vitpose_backbone.pth` (the ViTPose-H backbone its
/// training starts from) to a safetensors file with HaMeR's `backbone.*` names, for a
/// training config's `backbone_init` (by `xtask/scripts/convert_vitpose.py` in the venv).
pub fn run_vitpose(args: &[String]) -> Result<()> {
    let (mut pth, mut out) = (None, None);
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        let slot = match flag.as_str() {
            "--pth" => &mut pth,
            "--out" => &mut out,
            "-h" | "--help" => {
                println!("{VITPOSE_USAGE}");
                return Ok(());
            }
            other => bail!("unknown argument `{other}`\n{VITPOSE_USAGE}"),
        };
        *slot = Some(PathBuf::from(it.next().with_context(|| format!("{flag} needs a value\n{VITPOSE_USAGE}"))?));
    }
    let (Some(pth), Some(out)) = (pth, out) else {
        bail!("--pth and --out are required\n{VITPOSE_USAGE}");
    };
    if !pth.is_file() {
        bail!("checkpoint {} does not exist", pth.display());
    }
    let (venv, _) = setup::torch(setup::Mode::IfNeeded)?;
    let script = project_root().join("xtask/scripts/convert_vitpose.py");
    run_echo(Command::new(venv.join("bin").join("python")).arg(script).arg("--pth").arg(&pth).arg("--out").arg(&out))
}
