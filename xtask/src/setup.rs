//! `cargo xtask setup`: libtorch for tch, taken from PyPI's torch wheel.
//!
//! `tch 0.26` expects PyTorch 2.13.0. The only libtorch reachable from a plain
//! package registry is the one inside the `torch==2.13.0` wheel, so setup
//! creates a project-local venv (`.venv`, git-ignored), installs that wheel and
//! links its `torch/` folder (which holds `include/` and `lib/`) as
//! `.venv/libtorch`. `.cargo/config.toml` points `LIBTORCH` there, and the tch
//! crates' build script adds an rpath to `lib/`, so plain `cargo build`,
//! `cargo test` and `cargo run -p hamer` work without exported variables.
//!
//! Then it installs MediaPipe's hand models for `crates/detect` from PyPI's mediapipe
//! wheel (`models.rs`), the two npm packages the glTF tests run (`node.rs`), and Gloo's
//! headers for the c10d shim of `crates/dist` (`gloo.rs`).
//!
//! Idempotent: a finished torch setup is recorded in `.venv/hamer-setup.json` and a
//! second run only checks it; the models step checks the files it installed.
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::gloo;
use crate::models;
use crate::node;
use crate::shell::{project_root, run_echo};

/// The PyTorch release whose libtorch `tch 0.26` is built against.
pub const TORCH_VERSION: &str = "2.13.0";
/// Python packages the project's own scripts use (checkpoint conversion).
const EXTRA_PACKAGES: &[&str] = &["numpy", "safetensors", "pyyaml"];
/// Their import names, checked before deciding to run pip.
const EXTRA_IMPORTS: &str = "import numpy, safetensors, yaml";

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Mode {
    /// Verify everything, reinstalling what is missing (`cargo xtask setup`).
    Always,
    /// Return at once when the stamp file says setup already finished.
    IfNeeded,
}

/// Paths of a finished setup.
#[derive(Debug)]
pub struct Env {
    pub libtorch: PathBuf,
    /// The folder holding MediaPipe's hand models (`models.rs`).
    pub models: PathBuf,
}

/// The torch step, the hand-models step, the node step, then the Gloo step.
pub fn run(mode: Mode) -> Result<Env> {
    let (venv, libtorch) = torch(mode)?;
    let models = models::run(mode, &venv_python(&venv)).context("cannot install MediaPipe's hand models")?;
    node::run(mode).context("cannot install the node packages of the glTF tests")?;
    gloo::run(mode).context("cannot install Gloo's headers for crates/dist")?;
    Ok(Env { libtorch, models })
}

/// The torch step alone (tasks that need no hand models): the project venv with torch and
/// `.venv/libtorch`; returns `(venv, libtorch link)`.
pub fn torch(mode: Mode) -> Result<(PathBuf, PathBuf)> {
    let root = project_root();
    let venv = root.join(".venv");
    let link = venv.join("libtorch");
    let stamp = venv.join("hamer-setup.json");
    let expected_stamp = stamp_contents();

    if mode == Mode::IfNeeded
        && std::fs::read_to_string(&stamp).is_ok_and(|s| s == expected_stamp)
        && link.join("lib").is_dir()
    {
        eprintln!("xtask: torch setup already done ({}), skipping", venv.display());
        return Ok((venv, link));
    }

    let python = venv_python(&venv);
    if !python.exists() {
        let host = host_python()?;
        eprintln!("xtask: creating the project venv at {}", venv.display());
        run_echo(Command::new(&host).arg("-m").arg("venv").arg(&venv)).with_context(|| {
            format!(
                "could not create a venv with `{}` (on Debian/Ubuntu: apt-get install python3-venv)",
                host.display()
            )
        })?;
    } else {
        eprintln!("xtask: using the existing venv at {}", venv.display());
    }
    if Command::new(&python).args(["-m", "pip", "--version"]).output().map_or(true, |o| !o.status.success()) {
        bail!(
            "pip is missing in {} (on Debian/Ubuntu: apt-get install python3-pip python3-venv, then delete .venv and rerun)",
            venv.display()
        );
    }

    let have_torch = match torch_info(&python)? {
        Some((version, _)) if version_matches(&version) => {
            eprintln!("xtask: torch {version} already installed");
            true
        }
        Some((version, _)) => {
            eprintln!("xtask: torch {version} found, but tch needs {TORCH_VERSION}; reinstalling");
            false
        }
        None => false,
    };
    let have_extras = Command::new(&python)
        .args(["-c", EXTRA_IMPORTS])
        .output()
        .is_ok_and(|o| o.status.success());
    if have_torch && have_extras {
        eprintln!("xtask: all python packages present, skipping pip install");
    } else {
        if !have_torch {
            eprintln!(
                "xtask: installing torch=={TORCH_VERSION} from PyPI (about 4.7 GB with its CUDA runtime wheels; a few minutes)"
            );
        }
        let mut pip = Command::new(&python);
        pip.args(["-m", "pip", "install", "--disable-pip-version-check", "--progress-bar", "off"])
            .arg(format!("torch=={TORCH_VERSION}"))
            .args(EXTRA_PACKAGES);
        run_echo(&mut pip).context("pip could not install the python packages (is PyPI reachable?)")?;
    }
    let Some((version, torch_dir)) = torch_info(&python)? else {
        bail!("torch is still not importable from {} after pip install", python.display());
    };
    if !version_matches(&version) {
        bail!("the venv has torch {version}, but tch 0.26 needs {TORCH_VERSION}");
    }
    let torch_dir = PathBuf::from(torch_dir);
    for sub in ["include", "lib"] {
        if !torch_dir.join(sub).is_dir() {
            bail!("{} has no {sub}/ folder: not a libtorch-carrying torch wheel", torch_dir.display());
        }
    }

    replace_link(&torch_dir, &link)?;
    eprintln!("xtask: linked {} -> {}", link.display(), torch_dir.display());
    outfile::write(&stamp, &expected_stamp)?;
    eprintln!("xtask: torch setup done; plain `cargo build`, `cargo test` and `cargo run -p hamer` now find libtorch");
    Ok((venv, link))
}

fn stamp_contents() -> String {
    format!("{{\"torch\": \"{TORCH_VERSION}\", \"extra\": {EXTRA_PACKAGES:?}}}\n")
}

fn version_matches(version: &str) -> bool {
    version.split('+').next() == Some(TORCH_VERSION)
}

fn venv_python(venv: &Path) -> PathBuf {
    if cfg!(windows) {
        venv.join("Scripts").join("python.exe")
    } else {
        venv.join("bin").join("python")
    }
}

/// The interpreter that creates the venv: `$PYTHON`, else `python3`, else `python`.
fn host_python() -> Result<PathBuf> {
    let candidates: Vec<PathBuf> = match std::env::var_os("PYTHON") {
        Some(p) => vec![PathBuf::from(p)],
        None => vec!["python3".into(), "python".into()],
    };
    for c in &candidates {
        let ok = Command::new(c)
            .args(["-c", "import sys, venv; assert sys.version_info >= (3, 9)"])
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            return Ok(c.clone());
        }
    }
    bail!(
        "no usable python found (tried {}): setup needs python >= 3.9 with the venv module \
         (on Debian/Ubuntu: apt-get install python3 python3-venv python3-pip; or set PYTHON=/path/to/python3)",
        candidates.iter().map(|c| c.display().to_string()).collect::<Vec<_>>().join(", ")
    )
}

/// `(version, package folder)` of the venv's torch, or `None` if it is not importable.
fn torch_info(python: &Path) -> Result<Option<(String, String)>> {
    let out = Command::new(python)
        .args(["-c", "import os, torch; print(torch.__version__); print(os.path.dirname(torch.__file__))"])
        .output()
        .with_context(|| format!("cannot run {}", python.display()))?;
    if !out.status.success() {
        return Ok(None);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let mut lines = text.lines();
    match (lines.next(), lines.next()) {
        (Some(v), Some(d)) => Ok(Some((v.trim().to_owned(), d.trim().to_owned()))),
        _ => Ok(None),
    }
}

/// Points `link` at `target`, swapping links with a rename so that `.venv/libtorch` always
/// names a complete wheel. This is a symlink, not a file's contents, so it stays a plain
/// rename rather than an `outfile` write.
#[cfg(unix)]
fn replace_link(target: &Path, link: &Path) -> Result<()> {
    let tmp = link.with_extension("tmp-link");
    let _ = std::fs::remove_file(&tmp);
    std::os::unix::fs::symlink(target, &tmp)
        .with_context(|| format!("cannot create link {}", tmp.display()))?;
    std::fs::rename(&tmp, link).with_context(|| format!("cannot move link into place at {}", link.display()))
}

#[cfg(not(unix))]
fn replace_link(_target: &Path, _link: &Path) -> Result<()> {
    bail!("setup supports Linux and macOS only")
}
