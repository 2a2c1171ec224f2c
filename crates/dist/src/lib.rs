//! torch.distributed's engine from Rust: libtorch's own c10d (`TCPStore`,
//! `ProcessGroupGloo`) through a small C++ shim (`src/shim.cpp`, compiled against the
//! headers of the libtorch the workspace links), not a collective layer of our own.
//!
//! Gloo runs the collectives on the CPU (NCCL, in `libtorch_cuda.so`, is the next backend
//! to reach the same way). The rendezvous is the one torch.distributed's `env://` method
//! uses, from the variables the launchers set ([`Rendezvous::from_env`]):
//! - `torchrun`: `MASTER_ADDR`, `MASTER_PORT`, `RANK`, `WORLD_SIZE`, `LOCAL_RANK`; when
//!   `TORCHELASTIC_USE_AGENT_STORE` is `True`, every rank is a client of the store torchrun's
//!   agent already serves on `MASTER_PORT`, under the prefix
//!   `/worker/attempt_<TORCHELASTIC_RESTART_COUNT>` (as `torch.distributed` does);
//! - Slurm (`srun`): `SLURM_PROCID`, `SLURM_NTASKS`, `SLURM_LOCALID`, the master the first
//!   host of `SLURM_JOB_NODELIST` (or `SLURM_NODELIST`), `MASTER_PORT` or 29500;
//! - otherwise no rendezvous: one process, no group.
//!
//! Rank 0 serves the store otherwise. Every collective waits at most the group's timeout: a
//! peer that has died makes the others' calls fail with an error instead of hanging.
//!
//! ```no_run
//! use dist::{ProcessGroup, Rendezvous};
//! # fn main() -> Result<(), dist::DistError> {
//! if let Some(rdv) = Rendezvous::from_env()? {
//!     let pg = ProcessGroup::gloo(&rdv, std::time::Duration::from_secs(60))?;
//!     let mut t = tch::Tensor::ones([4], (tch::Kind::Float, tch::Device::Cpu));
//!     pg.all_reduce_sum(&mut t)?; // every element is now the world size
//! }
//! # Ok(())
//! # }
//! ```

use std::ffi::{c_char, c_int, CStr, CString};
use std::time::Duration;

/// Errors of the rendezvous and of collectives.
#[derive(Debug, thiserror::Error)]
pub enum DistError {
    /// A launcher variable is missing or malformed (names it).
    #[error("distributed environment: {0}")]
    Env(String),
    /// c10d raised an error (its message, with what was being done).
    #[error("{what} (rank {rank} of {world}): {message}")]
    C10d {
        /// The call.
        what: String,
        /// This process's rank and the world size.
        rank: usize,
        world: usize,
        /// c10d's message.
        message: String,
    },
    /// A tensor that Gloo cannot take (names why).
    #[error("{0}")]
    Tensor(String),
}

/// Where and as whom this process joins its group.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rendezvous {
    /// The store's host (rank 0's machine).
    pub master_addr: String,
    /// The store's port.
    pub master_port: u16,
    /// This process's rank, in `0..world_size`.
    pub rank: usize,
    /// Processes in the group.
    pub world_size: usize,
    /// This process's index on its machine (its GPU).
    pub local_rank: usize,
    /// Whether the store is served by the launcher (torchrun's agent): every rank is a client.
    pub launcher_store: bool,
    /// The store prefix every key lives under (torchrun's per-attempt prefix).
    pub prefix: String,
    /// Which launcher's variables these came from (`torchrun`, `slurm`).
    pub launcher: &'static str,
}

fn get(env: &dyn Fn(&str) -> Option<String>, key: &str) -> Result<String, DistError> {
    env(key).ok_or_else(|| DistError::Env(format!("{key} is not set")))
}

fn number<T: std::str::FromStr>(env: &dyn Fn(&str) -> Option<String>, key: &str) -> Result<T, DistError> {
    let v = get(env, key)?;
    v.trim().parse().map_err(|_| DistError::Env(format!("{key}={v:?} is not a valid number")))
}

/// The first host of a Slurm host list: `node[01-04,07],gpu2` → `node01`; `a,b` → `a`.
///
/// # Errors
/// [`DistError::Env`] for an empty or malformed list.
pub fn first_slurm_host(list: &str) -> Result<String, DistError> {
    let bad = || DistError::Env(format!("SLURM_JOB_NODELIST={list:?} is not a Slurm host list"));
    let list = list.trim();
    // The first entry ends at the first comma outside brackets.
    let mut depth = 0usize;
    let mut end = list.len();
    for (i, c) in list.char_indices() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.checked_sub(1).ok_or_else(bad)?,
            ',' if depth == 0 => {
                end = i;
                break;
            }
            _ => {}
        }
    }
    let first = &list[..end];
    let host = match first.find('[') {
        None => first.to_string(),
        Some(open) => {
            let close = first.rfind(']').filter(|&c| c > open).ok_or_else(bad)?;
            let range = first[open + 1..close].split(',').next().ok_or_else(bad)?;
            let start = range.split('-').next().ok_or_else(bad)?;
            if start.is_empty() || !start.chars().all(|c| c.is_ascii_digit()) {
                return Err(bad());
            }
            format!("{}{start}{}", &first[..open], &first[close + 1..])
        }
    };
    if host.is_empty() {
        return Err(bad());
    }
    Ok(host)
}

impl Rendezvous {
    /// The rendezvous of this process's environment (see the crate docs); `None` for a
    /// process started without a launcher.
    ///
    /// # Errors
    /// [`DistError::Env`] naming a missing or malformed variable, or a rank outside the world.
    pub fn from_env() -> Result<Option<Rendezvous>, DistError> {
        Self::from_vars(&|k| std::env::var(k).ok())
    }

    /// [`Rendezvous::from_env`] over any variable lookup (for tests and wrappers).
    ///
    /// # Errors
    /// As [`Rendezvous::from_env`].
    pub fn from_vars(env: &dyn Fn(&str) -> Option<String>) -> Result<Option<Rendezvous>, DistError> {
        let rdv = if env("RANK").is_some() || env("WORLD_SIZE").is_some() {
            let launcher_store = env("TORCHELASTIC_USE_AGENT_STORE").is_some_and(|v| v == "True");
            let attempt = env("TORCHELASTIC_RESTART_COUNT").unwrap_or_else(|| "0".into());
            Rendezvous {
                master_addr: get(env, "MASTER_ADDR")?,
                master_port: number(env, "MASTER_PORT")?,
                rank: number(env, "RANK")?,
                world_size: number(env, "WORLD_SIZE")?,
                local_rank: env("LOCAL_RANK").map_or(Ok(0), |_| number(env, "LOCAL_RANK"))?,
                launcher_store,
                prefix: if launcher_store { format!("/worker/attempt_{attempt}") } else { String::new() },
                launcher: "torchrun",
            }
        } else if env("SLURM_PROCID").is_some() {
            let nodes = env("SLURM_JOB_NODELIST").or_else(|| env("SLURM_NODELIST")).ok_or_else(|| DistError::Env("SLURM_PROCID is set but neither SLURM_JOB_NODELIST nor SLURM_NODELIST is".into()))?;
            Rendezvous {
                master_addr: env("MASTER_ADDR").map_or_else(|| first_slurm_host(&nodes), Ok)?,
                master_port: env("MASTER_PORT").map_or(Ok(29500), |_| number(env, "MASTER_PORT"))?,
                rank: number(env, "SLURM_PROCID")?,
                world_size: number(env, "SLURM_NTASKS")?,
                local_rank: env("SLURM_LOCALID").map_or(Ok(0), |_| number(env, "SLURM_LOCALID"))?,
                launcher_store: false,
                prefix: String::new(),
                launcher: "slurm",
            }
        } else {
            return Ok(None);
        };
        if rdv.world_size == 0 || rdv.rank >= rdv.world_size {
            return Err(DistError::Env(format!("rank {} is not in a world of {} processes", rdv.rank, rdv.world_size)));
        }
        Ok(Some(rdv))
    }
}

#[repr(C)]
struct RawGroup {
    _opaque: [u8; 0],
}

extern "C" {
    fn hamer_dist_free_error(err: *mut c_char);
    #[allow(clippy::too_many_arguments)]
    fn hamer_dist_gloo_new(host: *const c_char, port: u16, is_server: c_int, rank: c_int, world: c_int, timeout_ms: i64, prefix: *const c_char, interface_name: *const c_char, err: *mut *mut c_char) -> *mut RawGroup;
    fn hamer_dist_group_free(g: *mut RawGroup);
    fn hamer_dist_allreduce_sum(g: *mut RawGroup, t: *mut std::ffi::c_void, err: *mut *mut c_char) -> c_int;
    fn hamer_dist_allreduce_sum_autograd(g: *mut RawGroup, t: *mut std::ffi::c_void, err: *mut *mut c_char) -> *mut std::ffi::c_void;
    fn hamer_dist_broadcast(g: *mut RawGroup, t: *mut std::ffi::c_void, root: c_int, err: *mut *mut c_char) -> c_int;
    fn hamer_dist_barrier(g: *mut RawGroup, err: *mut *mut c_char) -> c_int;
}

/// Takes the shim's error string (freeing it).
fn take_error(err: *mut c_char) -> String {
    if err.is_null() {
        return "no message".into();
    }
    // SAFETY: the shim returns a NUL-terminated string it allocated, freed exactly once here.
    let s = unsafe { CStr::from_ptr(err) }.to_string_lossy().into_owned();
    unsafe { hamer_dist_free_error(err) };
    s
}

/// A c10d process group (Gloo) this process belongs to.
pub struct ProcessGroup {
    raw: *mut RawGroup,
    rank: usize,
    world: usize,
    timeout: Duration,
}

// SAFETY: c10d's process groups are used from one thread at a time here (every method takes
// `&self` but the group serialises its work internally; Gloo's calls are thread-safe).
unsafe impl Send for ProcessGroup {}
unsafe impl Sync for ProcessGroup {}

impl std::fmt::Debug for ProcessGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ProcessGroup").field("rank", &self.rank).field("world", &self.world).field("timeout", &self.timeout).finish()
    }
}

impl ProcessGroup {
    /// Joins the Gloo group of `rdv` (rank 0 serves the store unless the launcher does);
    /// every collective, and the joining itself, waits at most `timeout`. `GLOO_SOCKET_IFNAME`
    /// picks the network interface, as in torch.distributed.
    ///
    /// # Errors
    /// [`DistError::C10d`] when the store cannot be reached or the group not formed in time.
    pub fn gloo(rdv: &Rendezvous, timeout: Duration) -> Result<ProcessGroup, DistError> {
        let fail = |message: String| DistError::C10d { what: format!("joining the Gloo group at {}:{}", rdv.master_addr, rdv.master_port), rank: rdv.rank, world: rdv.world_size, message };
        let cstr = |s: &str| CString::new(s).map_err(|_| fail(format!("{s:?} holds a NUL byte")));
        let host = cstr(&rdv.master_addr)?;
        let prefix = cstr(&rdv.prefix)?;
        let iface = cstr(&std::env::var("GLOO_SOCKET_IFNAME").unwrap_or_default())?;
        let ms = i64::try_from(timeout.as_millis()).unwrap_or(i64::MAX).max(1);
        let is_server = c_int::from(rdv.rank == 0 && !rdv.launcher_store);
        let mut err = std::ptr::null_mut();
        // SAFETY: valid NUL-terminated strings outlive the call; the shim catches every C++
        // exception and reports it through `err`.
        let raw = unsafe { hamer_dist_gloo_new(host.as_ptr(), rdv.master_port, is_server, rdv.rank as c_int, rdv.world_size as c_int, ms, prefix.as_ptr(), iface.as_ptr(), &mut err) };
        if raw.is_null() {
            return Err(fail(take_error(err)));
        }
        Ok(ProcessGroup { raw, rank: rdv.rank, world: rdv.world_size, timeout })
    }

    /// This process's rank.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Processes in the group.
    pub fn world_size(&self) -> usize {
        self.world
    }

    /// The timeout of every collective.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    fn check(t: &tch::Tensor) -> Result<(), DistError> {
        if t.device() != tch::Device::Cpu {
            return Err(DistError::Tensor(format!("Gloo takes CPU tensors, this one is on {:?}", t.device())));
        }
        if !t.is_contiguous() {
            return Err(DistError::Tensor("Gloo takes contiguous tensors".into()));
        }
        Ok(())
    }

    fn call(&self, what: &str, f: impl FnOnce(*mut *mut c_char) -> c_int) -> Result<(), DistError> {
        let mut err = std::ptr::null_mut();
        if f(&mut err) != 0 {
            return Err(DistError::C10d { what: what.into(), rank: self.rank, world: self.world, message: take_error(err) });
        }
        Ok(())
    }

    /// Sums `t` over the group, in place.
    ///
    /// # Errors
    /// A non-CPU or non-contiguous tensor; a peer gone or too slow (the timeout).
    pub fn all_reduce_sum(&self, t: &mut tch::Tensor) -> Result<(), DistError> {
        Self::check(t)?;
        let ptr = t.as_mut_ptr().cast();
        // SAFETY: `ptr` is tch's live `at::Tensor*`; the shim only reads the handle.
        self.call("all-reduce", |err| unsafe { hamer_dist_allreduce_sum(self.raw, ptr, err) })
    }

    /// The sum of `t` over the group as a new tensor that autograd differentiates: its
    /// backward sums the incoming gradient over the group, so every rank's `t` receives the
    /// gradient of every rank's loss (what a statistic shared by the ranks, such as
    /// synchronised BatchNorm's, needs). Every rank must call it, and run the backward, in
    /// the same order.
    ///
    /// # Errors
    /// As [`ProcessGroup::all_reduce_sum`].
    pub fn all_reduce_sum_autograd(&self, t: &tch::Tensor) -> Result<tch::Tensor, DistError> {
        Self::check(t)?;
        let mut err = std::ptr::null_mut();
        let mut handle = t.shallow_clone();
        let ptr = handle.as_mut_ptr().cast();
        // SAFETY: `ptr` is tch's live `at::Tensor*`; the shim returns a new tensor handle
        // (owned by the returned tch::Tensor) or null with an error.
        let out = unsafe { hamer_dist_allreduce_sum_autograd(self.raw, ptr, &mut err) };
        if out.is_null() {
            return Err(DistError::C10d { what: "all-reduce (autograd)".into(), rank: self.rank, world: self.world, message: take_error(err) });
        }
        // SAFETY: a fresh `at::Tensor*` from the shim, owned from here on.
        Ok(unsafe { tch::Tensor::from_ptr(out.cast()) })
    }

    /// Copies rank `root`'s `t` into every rank's `t`, in place.
    ///
    /// # Errors
    /// As [`ProcessGroup::all_reduce_sum`]; a root outside the group.
    pub fn broadcast(&self, t: &mut tch::Tensor, root: usize) -> Result<(), DistError> {
        Self::check(t)?;
        if root >= self.world {
            return Err(DistError::Tensor(format!("broadcast root {root} is not in a world of {}", self.world)));
        }
        let ptr = t.as_mut_ptr().cast();
        // SAFETY: as in `all_reduce_sum`.
        self.call("broadcast", |err| unsafe { hamer_dist_broadcast(self.raw, ptr, root as c_int, err) })
    }

    /// Waits until every rank has reached the barrier.
    ///
    /// # Errors
    /// A peer gone or too slow (the timeout).
    pub fn barrier(&self) -> Result<(), DistError> {
        // SAFETY: the group is live.
        self.call("barrier", |err| unsafe { hamer_dist_barrier(self.raw, err) })
    }
}

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        // SAFETY: created by `hamer_dist_gloo_new`, freed once.
        unsafe { hamer_dist_group_free(self.raw) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn rdv(vars: &[(&str, &str)]) -> Result<Option<Rendezvous>, DistError> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Rendezvous::from_vars(&|k| map.get(k).cloned())
    }

    #[test]
    fn torchrun_and_slurm_variables_give_the_rendezvous() {
        assert_eq!(rdv(&[]).unwrap(), None);
        let t = rdv(&[("MASTER_ADDR", "10.0.0.1"), ("MASTER_PORT", "29400"), ("RANK", "3"), ("WORLD_SIZE", "8"), ("LOCAL_RANK", "3"), ("TORCHELASTIC_USE_AGENT_STORE", "True"), ("TORCHELASTIC_RESTART_COUNT", "2")]).unwrap().unwrap();
        assert_eq!((t.master_addr.as_str(), t.master_port, t.rank, t.world_size, t.local_rank, t.launcher_store, t.prefix.as_str(), t.launcher), ("10.0.0.1", 29400, 3, 8, 3, true, "/worker/attempt_2", "torchrun"));
        let s = rdv(&[("SLURM_PROCID", "5"), ("SLURM_NTASKS", "16"), ("SLURM_LOCALID", "1"), ("SLURM_JOB_NODELIST", "gpu[017-020,031],login1")]).unwrap().unwrap();
        assert_eq!((s.master_addr.as_str(), s.master_port, s.rank, s.world_size, s.local_rank, s.launcher_store, s.launcher), ("gpu017", 29500, 5, 16, 1, false, "slurm"));
        let e = rdv(&[("RANK", "0"), ("WORLD_SIZE", "2"), ("MASTER_PORT", "1")]).unwrap_err().to_string();
        assert!(e.contains("MASTER_ADDR is not set"), "{e}");
        let e = rdv(&[("RANK", "2"), ("WORLD_SIZE", "2"), ("MASTER_ADDR", "h"), ("MASTER_PORT", "1")]).unwrap_err().to_string();
        assert!(e.contains("rank 2 is not in a world of 2"), "{e}");
        let e = rdv(&[("RANK", "x"), ("WORLD_SIZE", "2"), ("MASTER_ADDR", "h"), ("MASTER_PORT", "1")]).unwrap_err().to_string();
        assert!(e.contains("RANK=\"x\" is not a valid number"), "{e}");
    }

    #[test]
    fn slurm_host_lists_give_their_first_host() {
        for (list, want) in [("node01", "node01"), ("a,b", "a"), ("node[01-04,07]", "node01"), ("rack1-n[3,5]-ib", "rack1-n3-ib"), ("gpu[7]", "gpu7"), ("x[10-12],y[1-2]", "x10")] {
            assert_eq!(first_slurm_host(list).unwrap(), want, "{list}");
        }
        for bad in ["", "node[", "node]01[", "n[a-b]"] {
            assert!(first_slurm_host(bad).is_err(), "{bad}");
        }
    }
}
