//! For the build scripts of the crates that link libtorch: an rpath to libtorch's `lib/`
//! folder, so their binaries, tests and examples run without `LD_LIBRARY_PATH`.
//!
//! A `cargo:rustc-link-arg` applies only to the package whose build script prints it, so
//! every tch-using package calls [`link_libtorch`] from a one-line `build.rs` (with this
//! crate as a build-dependency, without its `device` feature, so build scripts never
//! compile tch):
//!
//! ```no_run
//! // build.rs
//! fn main() {
//!     torch_env::build::link_libtorch();
//! }
//! ```
//!
//! `LIBTORCH` comes from `.cargo/config.toml` (the project venv's torch wheel, set up by
//! `cargo xtask setup`) or from the user's environment.
// The example above is a whole build.rs, `fn main` included.
#![allow(clippy::needless_doctest_main)]
use std::path::PathBuf;

/// The build-time variable that carries libtorch's `lib/` folder into the crate
/// (read by [`crate::device`] to load `libtorch_cuda.so`).
pub const LIB_DIR_VAR: &str = "HAMER_LIBTORCH_LIB";

/// Prints the cargo directives: rerun when `LIBTORCH` changes, an rpath to its `lib/`
/// folder (Linux and macOS), and [`LIB_DIR_VAR`] for the crate being built. Does nothing
/// when `LIBTORCH` is unset (tch's own discovery then applies).
pub fn link_libtorch() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Some(libtorch) = std::env::var_os("LIBTORCH") else {
        return;
    };
    let lib = PathBuf::from(libtorch).join("lib");
    // Resolve the venv link so the rpath survives a moved or re-created link.
    let lib = lib.canonicalize().unwrap_or(lib);
    let target_os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if target_os == "linux" || target_os == "macos" {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    }
    // The linker's --as-needed drops libtorch_cuda.so because no symbol of it is referenced
    // directly; the crate dlopens it from this folder (see `device`).
    println!("cargo:rustc-env={LIB_DIR_VAR}={}", lib.display());
}
