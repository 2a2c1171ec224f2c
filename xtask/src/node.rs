//! `cargo xtask setup`, third step: the Node packages the glTF tests run.
//!
//! `crates/mano/tests/gltf_consumers.rs` checks `mano::gltf`'s files with two independent
//! consumers from the npm registry, pinned in `crates/mano/tests/gltf-consumers/package.json`
//! and its lock file: the Khronos glTF-Validator (`gltf-validator`, the validator compiled to
//! JavaScript) and three.js (`three`, its `GLTFLoader` and animation mixer). This step runs
//! `npm ci` there, which installs exactly the locked versions into its `node_modules/`
//! (git-ignored). Node and npm themselves come from the system (Debian: `apt-get install
//! nodejs npm`).
//!
//! Idempotent: a copy of the lock file that was installed is kept as
//! `node_modules/.installed-lock.json`; [`Mode::IfNeeded`] skips `npm ci` while it matches.
use std::path::PathBuf;
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::setup::Mode;
use crate::shell::{project_root, run_echo};

/// The folder with the consumers' `package.json`.
pub fn consumers_dir() -> PathBuf {
    project_root().join("crates/mano/tests/gltf-consumers")
}

const STAMP: &str = "node_modules/.installed-lock.json";

pub fn run(mode: Mode) -> Result<PathBuf> {
    let dir = consumers_dir();
    let lock = std::fs::read(dir.join("package-lock.json")).with_context(|| format!("cannot read {}/package-lock.json", dir.display()))?;
    let stamp = dir.join(STAMP);
    if std::fs::read(&stamp).is_ok_and(|s| s == lock) && (mode == Mode::IfNeeded || installed(&dir)) {
        eprintln!("xtask: node packages for the glTF tests already in {}, skipping", dir.join("node_modules").display());
        return Ok(dir);
    }
    let npm_ok = Command::new("npm").arg("--version").output().is_ok_and(|o| o.status.success());
    let node_ok = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(npm_ok && node_ok) {
        bail!("node and npm are needed for the glTF consumer tests and were not found (on Debian/Ubuntu: apt-get install nodejs npm)");
    }
    eprintln!("xtask: installing the glTF tests' node packages (gltf-validator, three) with npm ci in {}", dir.display());
    let mut npm = Command::new("npm");
    npm.current_dir(&dir).args(["ci", "--no-audit", "--no-fund", "--loglevel=error"]);
    run_echo(&mut npm).context("npm ci failed (is the npm registry reachable?)")?;
    if !installed(&dir) {
        bail!("npm ci finished but {}/node_modules lacks gltf-validator or three", dir.display());
    }
    outfile::write(&stamp, &lock)?;
    Ok(dir)
}

/// Whether both packages are in place.
fn installed(dir: &std::path::Path) -> bool {
    ["gltf-validator/package.json", "three/package.json"].iter().all(|p| dir.join("node_modules").join(p).is_file())
}
