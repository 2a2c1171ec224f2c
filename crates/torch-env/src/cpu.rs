//! The CPU libtorch computes on, and pinning its instruction set so a CPU run gives the
//! same numbers on different x86-64 machines.
//!
//! libtorch picks its kernels by the CPU it finds: ATen's vectorised kernels (AVX2 or
//! AVX-512), MKL's GEMMs and oneDNN's convolutions each have a code path per instruction
//! set, and the paths round differently. One training step already differs in the 8th
//! digit of its loss between AVX2 and AVX-512 paths, and over a 1400-step run the
//! difference grows to a point of PCK. [`IsaPin::Avx2`] asks all three libraries for their
//! AVX2 paths, which every x86-64 CPU since 2013 (Intel Haswell, AMD Excavator / Zen)
//! runs, through their documented switches:
//!
//! | library | variable | value |
//! |---|---|---|
//! | ATen | `ATEN_CPU_CAPABILITY` | `avx2` |
//! | MKL (conditional numerical reproducibility) | `MKL_CBWR` | `AVX2` |
//! | oneDNN | `ONEDNN_MAX_CPU_ISA` | `AVX2` |
//!
//! Each library reads its variable once, the first time it runs, so [`IsaPin::apply`]
//! must be called before the process does any tensor work (first thing in `main`); child
//! processes inherit the variables. A variable the user has already set is left alone.
//!
//! ```
//! use torch_env::cpu::{CpuInfo, IsaPin};
//! assert_eq!("avx2".parse::<IsaPin>().unwrap(), IsaPin::Avx2);
//! assert!("sse9".parse::<IsaPin>().is_err());
//! let cpu = CpuInfo::parse("model name\t: Example CPU\nflags\t\t: fpu avx avx2 fma avx512f\n");
//! assert_eq!(cpu.model, "Example CPU");
//! assert_eq!(cpu.isa, ["avx2", "fma", "avx512f"]);
//! ```

use std::fmt;
use std::str::FromStr;

/// Instruction-set flags worth naming in a run's record (those libtorch's libraries
/// dispatch on), in this order.
const NOTABLE_FLAGS: [&str; 9] = ["avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16"];

/// What a run records about its CPU.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CpuInfo {
    /// `model name` of the first processor (empty when unknown).
    pub model: String,
    /// The [`NOTABLE_FLAGS`] the CPU has, in that order.
    pub isa: Vec<&'static str>,
    /// Logical CPUs this process may use.
    pub cores: usize,
}

impl CpuInfo {
    /// This machine's CPU, from `/proc/cpuinfo` (model and flags unknown elsewhere).
    pub fn current() -> CpuInfo {
        let mut info = std::fs::read_to_string("/proc/cpuinfo").map(|t| CpuInfo::parse(&t)).unwrap_or_else(|_| CpuInfo::parse(""));
        info.cores = std::thread::available_parallelism().map_or(1, |c| c.get());
        info
    }

    /// Reads the first processor's `model name` and `flags` lines of a `/proc/cpuinfo` text.
    pub fn parse(cpuinfo: &str) -> CpuInfo {
        let field = |name: &str| {
            cpuinfo.lines().find_map(|line| {
                let (key, value) = line.split_once(':')?;
                (key.trim() == name).then(|| value.trim().to_string())
            })
        };
        let flags = field("flags").unwrap_or_default();
        let have: Vec<&str> = flags.split_whitespace().collect();
        let isa = NOTABLE_FLAGS.iter().copied().filter(|f| have.contains(f)).collect();
        CpuInfo { model: field("model name").unwrap_or_default(), isa, cores: 1 }
    }

    /// Whether the CPU runs the AVX2 paths (AVX2 and FMA).
    pub fn has_avx2(&self) -> bool {
        self.isa.contains(&"avx2") && self.isa.contains(&"fma")
    }
}

impl fmt::Display for CpuInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let model = if self.model.is_empty() { "unknown CPU" } else { &self.model };
        write!(f, "{model}, {} logical CPUs", self.cores)?;
        if !self.isa.is_empty() {
            write!(f, ", {}", self.isa.join(" "))?;
        }
        Ok(())
    }
}

/// An instruction set to pin libtorch's CPU kernels to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum IsaPin {
    /// The AVX2 + FMA paths of ATen, MKL and oneDNN.
    Avx2,
}

/// Why a pin cannot be applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PinError {
    /// The CPU lacks the instruction set.
    Unsupported { pin: IsaPin, cpu: String },
    /// A name that is not a pin.
    Unknown(String),
}

impl fmt::Display for PinError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PinError::Unsupported { pin, cpu } => write!(f, "cpu_isa = \"{pin}\" needs a CPU with AVX2 and FMA; this one is {cpu} (remove cpu_isa to run on the CPU's own kernels)"),
            PinError::Unknown(name) => write!(f, "unknown instruction set `{name}` (expected avx2)"),
        }
    }
}

impl std::error::Error for PinError {}

impl FromStr for IsaPin {
    type Err = PinError;
    fn from_str(s: &str) -> Result<Self, PinError> {
        match s {
            "avx2" => Ok(IsaPin::Avx2),
            other => Err(PinError::Unknown(other.to_string())),
        }
    }
}

impl fmt::Display for IsaPin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            IsaPin::Avx2 => "avx2",
        })
    }
}

impl IsaPin {
    /// The environment variables of the pin, with their values.
    pub fn variables(self) -> [(&'static str, &'static str); 3] {
        match self {
            IsaPin::Avx2 => [("ATEN_CPU_CAPABILITY", "avx2"), ("MKL_CBWR", "AVX2"), ("ONEDNN_MAX_CPU_ISA", "AVX2")],
        }
    }

    /// Sets the pin's variables that are not set yet, for this process and its children,
    /// and returns every variable with the value now in effect. Call it before any tensor
    /// work and before the process starts threads.
    ///
    /// # Errors
    /// [`PinError::Unsupported`] on a CPU without the instruction set (on other
    /// architectures than x86-64 too: the variables mean nothing there).
    pub fn apply(self, cpu: &CpuInfo) -> Result<Vec<(&'static str, String)>, PinError> {
        if !cfg!(target_arch = "x86_64") || !cpu.has_avx2() {
            return Err(PinError::Unsupported { pin: self, cpu: cpu.to_string() });
        }
        Ok(self
            .variables()
            .into_iter()
            .map(|(name, value)| match std::env::var(name) {
                Ok(set) => (name, set),
                Err(_) => {
                    std::env::set_var(name, value);
                    (name, value.to_string())
                }
            })
            .collect())
    }
}

/// The pin variables set in this process's environment, by whoever set them.
pub fn pins_in_effect() -> Vec<(&'static str, String)> {
    IsaPin::Avx2.variables().into_iter().filter_map(|(name, _)| std::env::var(name).ok().map(|v| (name, v))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpuinfo_reads_the_first_processor() {
        let text = "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Processor @ 2.60GHz\nflags\t\t: fpu sse avx2 fma avx512f avx512bw avx512_vnni\n\n\
                    processor\t: 1\nmodel name\t: Other\nflags\t\t: fpu\n";
        let cpu = CpuInfo::parse(text);
        assert_eq!(cpu.model, "Intel(R) Xeon(R) Processor @ 2.60GHz");
        assert_eq!(cpu.isa, ["avx2", "fma", "avx512f", "avx512bw", "avx512_vnni"]);
        assert!(cpu.has_avx2());
        let old = CpuInfo::parse("model name : Old\nflags : sse4_2 avx\n");
        assert!(!old.has_avx2());
        assert_eq!(old.to_string(), "Old, 1 logical CPUs");
        assert_eq!(CpuInfo::parse("").to_string(), "unknown CPU, 1 logical CPUs");
    }

    #[test]
    fn a_cpu_without_avx2_refuses_the_pin() {
        let old = CpuInfo::parse("model name : Old\nflags : sse4_2 avx\n");
        let err = IsaPin::Avx2.apply(&old).unwrap_err();
        assert!(err.to_string().contains("needs a CPU with AVX2 and FMA; this one is Old"), "{err}");
        assert_eq!("avx512".parse::<IsaPin>().unwrap_err().to_string(), "unknown instruction set `avx512` (expected avx2)");
    }
}
