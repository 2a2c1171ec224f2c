//! Compiles `src/shim.cpp` against the headers of the libtorch the workspace links
//! (`LIBTORCH`, the project venv's torch wheel) and of Gloo (`GLOO_INCLUDE`, else the
//! system's: Debian's and Ubuntu's `libgloo-dev`, which `cargo xtask setup` installs), with
//! the flags torch-sys compiles its own C++ with; links `libtorch_cpu` and `libc10`.
use std::path::PathBuf;

fn main() {
    torch_env::build::link_libtorch();
    println!("cargo:rerun-if-changed=src/shim.cpp");
    println!("cargo:rerun-if-env-changed=GLOO_INCLUDE");
    let Some(libtorch) = std::env::var_os("LIBTORCH").map(PathBuf::from) else {
        panic!("LIBTORCH is not set: run `cargo xtask setup` (it makes the project venv that .cargo/config.toml points LIBTORCH at)");
    };
    let gloo = std::env::var_os("GLOO_INCLUDE").map(PathBuf::from);
    let gloo_dir = gloo.clone().unwrap_or_else(|| PathBuf::from("/usr/include"));
    if !gloo_dir.join("gloo/algorithm.h").is_file() {
        panic!(
            "Gloo's headers are not in {}: the c10d shim needs them (libtorch carries Gloo's code, not its headers). \
             On Debian/Ubuntu: apt-get install libgloo-dev (`cargo xtask setup` does it when run as root), or set GLOO_INCLUDE to a folder holding gloo/",
            gloo_dir.display()
        );
    }
    let mut build = cc::Build::new();
    build
        .cpp(true)
        .pic(true)
        .warnings(false)
        .include(libtorch.join("include"))
        .include(libtorch.join("include/torch/csrc/api/include"))
        .flag("-std=c++17")
        .flag("-D_GLIBCXX_USE_CXX11_ABI=1")
        .flag("-DGLOG_USE_GLOG_EXPORT")
        // The c10d headers declare Gloo's process group only for builds with Gloo, as
        // the wheel's libtorch is.
        .flag("-DUSE_C10D_GLOO")
        .file("src/shim.cpp");
    if let Some(g) = &gloo {
        build.include(g);
    }
    build.compile("hamer_dist_shim");
    let lib = libtorch.join("lib");
    println!("cargo:rustc-link-search=native={}", lib.display());
    println!("cargo:rustc-link-lib=dylib=torch_cpu");
    println!("cargo:rustc-link-lib=dylib=c10");
}
