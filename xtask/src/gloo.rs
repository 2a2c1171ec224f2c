//! `cargo xtask setup`, fourth step: Gloo's headers for the c10d shim of `crates/dist`.
//!
//! libtorch (the torch wheel) carries Gloo's code inside `libtorch_cpu.so` and c10d's
//! headers, but not Gloo's headers, which c10d's `ProcessGroupGloo.hpp` includes. Debian's
//! and Ubuntu's `libgloo-dev` provides them under `/usr/include/gloo`; this step installs it
//! with apt-get when setup runs as root and the headers are missing (a user can instead
//! point `GLOO_INCLUDE` at any folder holding `gloo/`).
use std::path::PathBuf;
use std::process::Command;

use anyhow::{bail, Result};

use crate::setup::Mode;
use crate::shell::run_echo;

/// Where the build script of `crates/dist` looks for `gloo/algorithm.h`.
fn include_dir() -> PathBuf {
    std::env::var_os("GLOO_INCLUDE").map_or_else(|| PathBuf::from("/usr/include"), PathBuf::from)
}

fn present() -> bool {
    include_dir().join("gloo/algorithm.h").is_file()
}

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
}

fn apt_install() -> bool {
    let mut cmd = Command::new("apt-get");
    cmd.env("DEBIAN_FRONTEND", "noninteractive").args(["install", "-y", "-q", "--no-install-recommends", "libgloo-dev"]);
    run_echo(&mut cmd).is_ok()
}

pub fn run(_mode: Mode) -> Result<()> {
    if present() {
        eprintln!("xtask: Gloo's headers found in {}", include_dir().display());
        return Ok(());
    }
    let hint = "the c10d shim of crates/dist needs Gloo's headers: on Debian/Ubuntu `apt-get install libgloo-dev` (as root), or set GLOO_INCLUDE to a folder holding gloo/";
    if !is_root() {
        bail!("{hint}");
    }
    eprintln!("xtask: installing Gloo's headers (Debian's libgloo-dev) for crates/dist");
    if !apt_install() {
        // A fresh machine may have no package lists yet.
        let mut update = Command::new("apt-get");
        update.env("DEBIAN_FRONTEND", "noninteractive").args(["update", "-q"]);
        if run_echo(&mut update).is_err() || !apt_install() {
            bail!("apt-get could not install libgloo-dev; {hint}");
        }
    }
    if !present() {
        bail!("libgloo-dev was installed but {}/gloo/algorithm.h is missing; {hint}", include_dir().display());
    }
    Ok(())
}
