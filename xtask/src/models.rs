//! `cargo xtask setup`, second step: MediaPipe's hand models for `crates/detect`.
//!
//! The palm detector and the hand landmark model that MediaPipe Hands runs ship inside
//! PyPI's `mediapipe==0.10.21` wheel (the last release that bundles them). Setup fetches that
//! wheel with the venv's pip (`pip download`, no install: no MediaPipe code runs here or at
//! run time), reads the two `.tflite` files and the wheel's Apache-2.0 licence out of it
//! with the `zip` crate, checks the models' sha256 and installs them atomically (`outfile`)
//! into the models folder, with the licence as `LICENSE-mediapipe.txt` and a `README.md`
//! saying where the files came from.
//!
//! The models folder is `$HAMER_MODELS` if set, else `$XDG_DATA_HOME/hamer/models`, else
//! `$HOME/.local/share/hamer/models`; `detect::models` looks in the same place.
//!
//! Idempotent: with the files already in place (and, in [`Mode::Always`], their sha256
//! right) nothing is downloaded. [`Mode::IfNeeded`] only compares names and sizes.
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context, Result};

use crate::setup::Mode;
use crate::shell::run_echo;

use mediapipe_models::{sha256_hex, ModelFile, LICENSE_IN_WHEEL, LICENSE_NAME, MEDIAPIPE_VERSION, MODELS};

const README_NAME: &str = "README.md";

/// The models folder (see the module docs).
pub fn models_dir() -> Result<PathBuf> {
    mediapipe_models::default_dir().context("no folder for the hand models: set HAMER_MODELS (or XDG_DATA_HOME or HOME)")
}

/// Installs the models into [`models_dir`] unless they are already there; `python` is the
/// venv's interpreter, whose pip downloads the wheel. Returns the models folder.
pub fn run(mode: Mode, python: &Path) -> Result<PathBuf> {
    let dir = models_dir()?;
    if mode == Mode::IfNeeded && sizes_match(&dir) {
        eprintln!("xtask: hand models already in {}, skipping", dir.display());
        return Ok(dir);
    }
    let models_ok = MODELS.iter().all(|m| model_ok(&dir, m));
    let readme = readme_text();
    let readme_ok = std::fs::read_to_string(dir.join(README_NAME)).is_ok_and(|s| s == readme);
    if models_ok && dir.join(LICENSE_NAME).is_file() && readme_ok {
        eprintln!("xtask: hand models verified in {}", dir.display());
        return Ok(dir);
    }

    let tmp = tempfile::tempdir().context("cannot create a temporary folder for the mediapipe wheel")?;
    eprintln!("xtask: fetching PyPI's mediapipe=={MEDIAPIPE_VERSION} wheel (about 36 MB) for its hand models");
    let mut pip = Command::new(python);
    pip.args(["-m", "pip", "download", "--disable-pip-version-check", "--progress-bar", "off"])
        .args(["--no-deps", "--only-binary=:all:", "--python-version", "3.11"])
        .args(["--platform", "manylinux_2_28_x86_64"])
        .arg(format!("mediapipe=={MEDIAPIPE_VERSION}"))
        .arg("-d")
        .arg(tmp.path());
    run_echo(&mut pip).context("pip could not download the mediapipe wheel (is PyPI reachable?)")?;
    let wheel = find_wheel(tmp.path())?;
    install_from_wheel(&wheel, &dir)?;
    eprintln!("xtask: hand models installed in {}", dir.display());
    Ok(dir)
}

/// Reads the models and the licence out of `wheel`, checks the models' sha256, and writes
/// them, the licence and the README into `dir` (each file atomically).
fn install_from_wheel(wheel: &Path, dir: &Path) -> Result<()> {
    let file = std::fs::File::open(wheel).with_context(|| format!("cannot open {}", wheel.display()))?;
    let mut archive = zip::ZipArchive::new(file).with_context(|| format!("{} is not a wheel (zip) file", wheel.display()))?;
    let mut read = |name: &str| -> Result<Vec<u8>> {
        let mut entry = archive.by_name(name).with_context(|| format!("{} has no {name}", wheel.display()))?;
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).with_context(|| format!("cannot read {name} from {}", wheel.display()))?;
        Ok(bytes)
    };
    let mut files = Vec::new();
    for m in &MODELS {
        let bytes = read(m.wheel_path)?;
        let found = sha256_hex(&bytes);
        if found != m.sha256 {
            bail!("{} in {} has sha256 {found}, expected {}", m.wheel_path, wheel.display(), m.sha256);
        }
        files.push((m.file_name, bytes));
    }
    files.push((LICENSE_NAME, read(LICENSE_IN_WHEEL)?));
    files.push((README_NAME, readme_text().into_bytes()));

    std::fs::create_dir_all(dir).with_context(|| format!("cannot create the models folder {}", dir.display()))?;
    for (name, bytes) in files {
        outfile::write(dir.join(name), bytes)?;
    }
    Ok(())
}

/// The one mediapipe wheel pip put into `dir`.
fn find_wheel(dir: &Path) -> Result<PathBuf> {
    let prefix = format!("mediapipe-{MEDIAPIPE_VERSION}-");
    let entries = std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    for entry in entries {
        let path = entry.with_context(|| format!("cannot list {}", dir.display()))?.path();
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if name.starts_with(&prefix) && name.ends_with(".whl") {
            return Ok(path);
        }
    }
    bail!("pip reported success but left no mediapipe-{MEDIAPIPE_VERSION} wheel in {}", dir.display())
}

/// Whether every file is present and the models have their expected sizes (no hashing).
fn sizes_match(dir: &Path) -> bool {
    MODELS.iter().all(|m| std::fs::metadata(dir.join(m.file_name)).is_ok_and(|md| md.len() == m.size))
        && dir.join(LICENSE_NAME).is_file()
        && dir.join(README_NAME).is_file()
}

/// Whether `dir` holds model `m` with the right sha256; says so when a file is there but wrong.
fn model_ok(dir: &Path, m: &ModelFile) -> bool {
    let path = dir.join(m.file_name);
    match std::fs::read(&path) {
        Ok(bytes) => {
            let found = sha256_hex(&bytes);
            if found != m.sha256 {
                eprintln!("xtask: {} has sha256 {found}, expected {}; replacing it", path.display(), m.sha256);
            }
            found == m.sha256
        }
        Err(_) => false,
    }
}

fn readme_text() -> String {
    let mut rows = String::new();
    for m in &MODELS {
        rows.push_str(&format!("| `{}` | `{}` | {} |\n", m.file_name, m.wheel_path, m.sha256));
    }
    format!(
        "# Hand models (MediaPipe)\n\n\
         MediaPipe's palm detector and hand landmark model, used by the `detect` crate of the \
         HaMeR workspace (`hamer detect`). `cargo xtask setup` took them unchanged from PyPI's \
         `mediapipe=={MEDIAPIPE_VERSION}` wheel:\n\n\
         | file | path in the wheel | sha256 |\n|---|---|---|\n{rows}\n\
         They are distributed under the Apache License 2.0. `{LICENSE_NAME}` is the licence file \
         of that wheel (`{LICENSE_IN_WHEEL}`).\n"
    )
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    /// A wheel-shaped zip holding `models` (path, bytes) and a licence.
    fn fake_wheel(dir: &Path, models: &[(&str, &[u8])]) -> PathBuf {
        let path = dir.join("mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl");
        let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
        let opts = zip::write::FileOptions::default();
        for (name, bytes) in models {
            zip.start_file(*name, opts).unwrap();
            zip.write_all(bytes).unwrap();
        }
        zip.start_file(LICENSE_IN_WHEEL, opts).unwrap();
        zip.write_all(b"Apache License").unwrap();
        zip.finish().unwrap();
        path
    }

    #[test]
    fn a_wheel_with_other_model_bytes_is_refused_and_installs_nothing() {
        let tmp = tempfile::tempdir().unwrap();
        let wheel = fake_wheel(tmp.path(), &[(MODELS[0].wheel_path, b"not a model"), (MODELS[1].wheel_path, b"x")]);
        let dir = tmp.path().join("models");
        let err = install_from_wheel(&wheel, &dir).unwrap_err().to_string();
        assert!(err.contains("palm_detection_full.tflite") && err.contains(MODELS[0].sha256), "{err}");
        assert!(!dir.exists());
    }

    #[test]
    fn a_wheel_without_the_models_names_the_missing_entry() {
        let tmp = tempfile::tempdir().unwrap();
        let wheel = fake_wheel(tmp.path(), &[]);
        let err = install_from_wheel(&wheel, &tmp.path().join("models")).unwrap_err().to_string();
        assert!(err.contains("has no mediapipe/modules/palm_detection/palm_detection_full.tflite"), "{err}");
    }

    #[test]
    fn the_readme_lists_both_models_and_the_licence() {
        let text = readme_text();
        for m in &MODELS {
            assert!(text.contains(m.file_name) && text.contains(m.sha256));
        }
        assert!(text.contains("Apache License 2.0") && text.contains(LICENSE_NAME));
    }
}
