//! Where libtorch comes from and which device it runs on, for every crate of the
//! workspace that links it (`vit`, `heads`, `hamer`, `ablate`).
//!
//! # Modules
//! * [`build`]: for build scripts (no dependencies): [`build::link_libtorch`] gives a
//!   package's binaries an rpath to the libtorch they were linked against.
//! * [`cpu`]: the CPU a run computes on ([`cpu::CpuInfo`]) and [`cpu::IsaPin`], which pins
//!   libtorch's CPU kernels to one instruction set so runs agree across machines.
//! * [`device`] (feature `device`, needs tch): [`device::parse_device`] turns `cpu`,
//!   `cuda`, `cuda:N` into a [`tch::Device`], loading libtorch's CUDA library first so a
//!   PyPI wheel's CUDA backend registers.
//!
//! ```no_run
//! # #[cfg(feature = "device")] {
//! let device = torch_env::device::parse_device("cpu")?;
//! assert_eq!(device, tch::Device::Cpu);
//! # }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod build;
pub mod cpu;
#[cfg(feature = "device")]
pub mod device;
