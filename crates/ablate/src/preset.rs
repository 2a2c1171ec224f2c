//! Presets of the grid: the grid's own numbers (seed, sample counts, the small-data
//! share, renders, figure rows, processes, the pretraining set) and the names of the
//! training presets its cells and their backbones' pretraining train
//! ([`hamer::train::presets`]); the same code runs them all.
//!
//! - `smoke`: seconds; the integration test runs it (`smoke_resnet`, `smoke_vit`).
//! - `cpu`: sized for a 2-core machine (14 to 30 minutes including data, by the CPU; `cpu_resnet`,
//!   `cpu_vit`, their backbones starting from the shipped pretraining), libtorch's CPU
//!   kernels pinned to AVX2 (`cpu_isa`) so the numbers are the same on every x86-64 machine.
//! - `paper`: ResNet-50 and ViT-H/16 at 256x192 with the paper's schedule, for a GPU
//!   (`hamer_resnet50`, `hamer`).
//!
//! A training preset is named, or given as a `.toml` file (relative to the preset
//! file's folder). The grid gives every cell and pretraining run the preset's seed; the
//! synthetic frames are as large as the cells' input crops.
//!
//! ```
//! let p = ablate::preset::Preset::load("cpu").unwrap();
//! assert_eq!(p.image_size(), 128);
//! assert_eq!(p.cells.resnet.schedule.steps, 1400);
//! ```
use std::path::{Path, PathBuf};

use serde::Deserialize;

use data::synth::SynthConfig;
use hamer::train::{presets, BackboneInit, Objective, TrainConfig};
use torch_env::cpu::IsaPin;

/// A backbone family; `--family resnet|vit` on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Family {
    Resnet,
    Vit,
}

impl Family {
    /// Both families, in the grid's order.
    pub const ALL: [Family; 2] = [Family::Resnet, Family::Vit];

    /// `resnet` / `vit`, as in stage folders, shipped file names and `--family`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Resnet => "resnet",
            Self::Vit => "vit",
        }
    }
}

/// One value per backbone family (`{ resnet = ..., vit = ... }` in TOML).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Families<T> {
    /// The ResNet family (the base design).
    pub resnet: T,
    /// The ViT family (the large model).
    pub vit: T,
}

impl<T> Families<T> {
    pub fn get(&self, family: Family) -> &T {
        match family {
            Family::Resnet => &self.resnet,
            Family::Vit => &self.vit,
        }
    }

    fn try_map<U, E>(self, mut f: impl FnMut(Family, T) -> Result<U, E>) -> Result<Families<U>, E> {
        Ok(Families { resnet: f(Family::Resnet, self.resnet)?, vit: f(Family::Vit, self.vit)? })
    }
}

/// A preset, its training presets resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct Preset {
    pub name: String,
    pub seed: u64,
    /// Training samples ("all of the data").
    pub train_count: usize,
    /// Test samples per domain.
    pub test_count: usize,
    /// Validation samples (for the PCK curves), spread over the wild domains.
    pub val_count: usize,
    /// The "small data" share (the paper's base design uses 1/4).
    pub small_fraction: f64,
    /// Anti-aliasing samples of the synthetic renders.
    pub spp: u32,
    /// Test samples per domain shown in the figure sheets.
    pub figure_rows_per_domain: usize,
    /// Cells trained at once, each in its own process with an equal share of the
    /// machine's cores (1: one after another in the grid's own process).
    /// Processes, not threads: libtorch's random generator is global to a process.
    pub cell_processes: usize,
    /// On the CPU, the instruction set libtorch's kernels are pinned to
    /// ([`torch_env::cpu::IsaPin`]), so the grid's numbers are the same on every machine
    /// that has it; `None`: each machine's own kernels (numbers differ by rounding).
    pub cpu_isa: Option<IsaPin>,
    /// Each family's cell config (seed: the preset's; the grid sets the data fraction
    /// and the backbone's starting weights).
    pub cells: Families<TrainConfig>,
    /// 2D keypoint pretraining of each backbone family before the cells (the stand-in
    /// for the ViTPose / ImageNet weights the paper's backbones start from); absent:
    /// the cells train their backbones from scratch.
    pub pretrain: Option<Pretrain>,
}

/// The pretraining stage: one run per backbone family on its own synthetic set
/// (disjoint from the cells' training data, the same for both data scales).
#[derive(Clone, Debug, PartialEq)]
pub struct Pretrain {
    /// Samples of the pretraining set.
    pub count: usize,
    /// Seed of the pretraining set (the preset's seed + 3000 unless given).
    pub seed: u64,
    /// Domains of the pretraining set.
    pub mixture: PretrainMixture,
    /// Backbones made earlier by this stage (`--pretrain-only`) and shipped, like the
    /// paper's downloaded ViTPose / ImageNet weights: when set, the cells start from
    /// these and the stage does not run. Each has a JSON record of the run that made it.
    pub weights: Option<Families<BackboneInit>>,
    /// Each family's pretraining config (objective `keypoints_2d`, seed: the preset's).
    pub configs: Families<TrainConfig>,
}

/// Domains of the pretraining set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PretrainMixture {
    /// The cells' training mixture (mostly studio).
    #[default]
    Training,
    /// The four domains in equal shares (ViTPose's COCO is in-the-wild imagery).
    Even,
}

/// A preset file (`crates/ablate/presets/<name>.toml`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PresetFile {
    name: String,
    seed: u64,
    train_count: usize,
    test_count: usize,
    val_count: usize,
    small_fraction: f64,
    spp: u32,
    figure_rows_per_domain: usize,
    #[serde(default = "one")]
    cell_processes: usize,
    #[serde(default)]
    cpu_isa: Option<String>,
    /// The training presets of the cells.
    cells: Families<String>,
    #[serde(default)]
    pretrain: Option<PretrainFile>,
}

fn one() -> usize {
    1
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PretrainFile {
    count: usize,
    #[serde(default)]
    seed: Option<u64>,
    #[serde(default)]
    mixture: PretrainMixture,
    /// `shipped:NAME` or a safetensors file (relative to the preset file's folder).
    #[serde(default)]
    weights: Option<Families<BackboneInit>>,
    /// The training presets of the pretraining runs.
    presets: Families<String>,
}

/// Errors of presets.
#[derive(Debug, thiserror::Error)]
pub enum PresetError {
    #[error("unknown preset `{0}` (expected smoke, cpu or paper, or a path to a preset .toml)")]
    Unknown(String),
    #[error("preset {source_name}: {message}")]
    Parse { source_name: String, message: String },
    #[error("preset {source_name}: unknown training preset `{name}` (expected one of {known:?} or a .toml file)")]
    UnknownTraining { source_name: String, name: String, known: &'static [&'static str] },
    #[error("preset {source_name}: training preset {reference}: {error}")]
    Training { source_name: String, reference: String, error: Box<hamer::train::TrainError> },
}

impl Preset {
    /// A built-in preset by name, or a preset file by path.
    ///
    /// # Errors
    /// An unknown name, a file that cannot be read or parsed, an unknown or invalid
    /// training preset, or numbers that do not fit together (the error names the preset).
    pub fn load(name_or_path: &str) -> Result<Self, PresetError> {
        let (text, dir) = match name_or_path {
            "smoke" => (include_str!("../presets/smoke.toml").to_string(), None),
            "cpu" => (include_str!("../presets/cpu.toml").to_string(), None),
            "paper" => (include_str!("../presets/paper.toml").to_string(), None),
            path if path.ends_with(".toml") => {
                let text = std::fs::read_to_string(path).map_err(|e| PresetError::Parse { source_name: path.into(), message: e.to_string() })?;
                (text, Some(Path::new(path).parent().map(Path::to_path_buf).unwrap_or_default()))
            }
            other => return Err(PresetError::Unknown(other.into())),
        };
        let source = name_or_path.to_string();
        let bad = |message: String| PresetError::Parse { source_name: source.clone(), message };
        let file: PresetFile = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
        if !(file.small_fraction > 0.0 && file.small_fraction <= 1.0) || file.train_count == 0 || file.test_count == 0 || file.pretrain.as_ref().is_some_and(|pre| pre.count == 0) {
            return Err(bad("small_fraction must be in (0, 1] and the sample counts positive".into()));
        }
        if !(1..=4).contains(&file.cell_processes) {
            return Err(bad(format!("cell_processes must be 1 to 4 (the grid has four cells), not {}", file.cell_processes)));
        }
        let cpu_isa = file.cpu_isa.as_deref().map(str::parse::<IsaPin>).transpose().map_err(|e| bad(format!("cpu_isa: {e}")))?;
        let resolve = |reference: String| training(&reference, dir.as_deref(), file.seed, &source);
        let cells = file.cells.try_map(|_, r| resolve(r))?;
        for family in Family::ALL {
            if !matches!(cells.get(family).objective, Objective::Hamer { .. }) {
                return Err(bad(format!("the {} cells' training preset does not have the HaMeR objective", family.name())));
            }
        }
        let image_size = cells.resnet.model.image_size;
        let size_mismatch = |other: i64| bad(format!("the cells and pretraining runs must share one crop size (the synthetic frames' side), got {image_size} and {other}"));
        if cells.vit.model.image_size != image_size {
            return Err(size_mismatch(cells.vit.model.image_size));
        }
        let pretrain = match file.pretrain {
            None => None,
            Some(pre) => {
                let configs = pre.presets.try_map(|_, r| resolve(r))?;
                for family in Family::ALL {
                    let (cfg, cell) = (configs.get(family), cells.get(family));
                    if cfg.model.image_size != image_size {
                        return Err(size_mismatch(cfg.model.image_size));
                    }
                    if cfg.objective != (Objective::Keypoints2d {}) || cfg.model.backbone != cell.model.backbone {
                        return Err(bad(format!("the {} pretraining must be a keypoints_2d run of the cells' backbone", family.name())));
                    }
                }
                let weights = pre.weights.map(|w| w.try_map(|_, init| Ok::<_, PresetError>(relative_to(init, dir.as_deref())))).transpose()?;
                Some(Pretrain { count: pre.count, seed: pre.seed.unwrap_or(file.seed + 3000), mixture: pre.mixture, weights, configs })
            }
        };
        Ok(Preset {
            name: file.name,
            seed: file.seed,
            train_count: file.train_count,
            test_count: file.test_count,
            val_count: file.val_count,
            small_fraction: file.small_fraction,
            spp: file.spp,
            figure_rows_per_domain: file.figure_rows_per_domain,
            cell_processes: file.cell_processes,
            cpu_isa,
            cells,
            pretrain,
        })
    }

    /// Side of the synthetic frames: the cells' input crop.
    pub fn image_size(&self) -> u32 {
        // Checked at load time to be a valid crop side (64..=1024) shared by every run.
        self.cells.resnet.model.image_size as u32
    }

    /// The pretraining set (`None` without `[pretrain]`).
    pub fn pretrain_set(&self) -> Option<SynthConfig> {
        let pre = self.pretrain.as_ref()?;
        let cfg = match pre.mixture {
            PretrainMixture::Training => SynthConfig::training(pre.seed, pre.count, self.image_size()),
            PretrainMixture::Even => SynthConfig::even(pre.seed, pre.count, self.image_size()),
        };
        Some(SynthConfig { spp: self.spp, ..cfg })
    }

    /// The shipped weights of a family (`None` when the preset ships none).
    pub fn shipped_weights(&self, family: Family) -> Option<&BackboneInit> {
        Some(self.pretrain.as_ref()?.weights.as_ref()?.get(family))
    }
}

/// A training preset named in preset `source`: a built-in name or a `.toml` file relative
/// to the preset's folder `dir`; its seed becomes the preset's.
fn training(reference: &str, dir: Option<&Path>, seed: u64, source: &str) -> Result<TrainConfig, PresetError> {
    let failed = |error| PresetError::Training { source_name: source.into(), reference: reference.into(), error: Box::new(error) };
    let mut cfg = if reference.ends_with(".toml") {
        let path = lexical(&dir.unwrap_or(Path::new("")).join(reference));
        let text = std::fs::read_to_string(&path).map_err(|e| failed(hamer::train::TrainError::Io { path: path.clone(), message: e.to_string() }))?;
        TrainConfig::from_toml_str(&text, &path.display().to_string()).map_err(failed)?
    } else {
        presets::preset(reference).ok_or_else(|| PresetError::UnknownTraining { source_name: source.into(), name: reference.into(), known: &presets::NAMES })?
    };
    cfg.seed = seed;
    Ok(cfg)
}

/// A file path of a preset file resolves from the file's folder.
fn relative_to(init: BackboneInit, dir: Option<&Path>) -> BackboneInit {
    match (init, dir) {
        (BackboneInit::File(path), Some(dir)) => BackboneInit::File(lexical(&dir.join(path))),
        (init, _) => init,
    }
}

/// `path` with `.` dropped and `dir/..` folded, without touching the file system.
fn lexical(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use data::augment::AugmentConfig;

    #[test]
    fn built_in_presets_parse_and_build_valid_cells() {
        for name in ["smoke", "cpu", "paper"] {
            let p = Preset::load(name).unwrap();
            assert_eq!(p.name, name);
            for family in Family::ALL {
                p.cells.get(family).validate(name).unwrap();
                assert_eq!(p.cells.get(family).seed, p.seed);
                if let Some(pre) = &p.pretrain {
                    pre.configs.get(family).validate(name).unwrap();
                    assert_eq!(pre.configs.get(family).objective, Objective::Keypoints2d {});
                }
            }
        }
        assert!(matches!(Preset::load("huge"), Err(PresetError::Unknown(_))));
        // The paper preset trains with HaMeR's augmentation; every preset's pretraining
        // does too (the shipped backbones were made with it).
        let paper = Preset::load("paper").unwrap();
        assert_eq!(paper.cells.vit.augment, AugmentConfig::hamer());
        assert_eq!((paper.image_size(), paper.cells.vit.model.clone()), (256, hamer::model::Config::hamer()));
        for name in ["smoke", "cpu", "paper"] {
            if let Some(pre) = &Preset::load(name).unwrap().pretrain {
                assert_eq!(pre.configs.resnet.augment, AugmentConfig::hamer(), "{name}");
            }
        }
        // The cpu preset ships both backbones, embedded in the library, and pins the CPU
        // kernels so its reference numbers reproduce on other machines; the others do not.
        let cpu = Preset::load("cpu").unwrap();
        assert_eq!(cpu.cpu_isa, Some(IsaPin::Avx2));
        assert_eq!((Preset::load("smoke").unwrap().cpu_isa, Preset::load("paper").unwrap().cpu_isa), (None, None));
        for family in Family::ALL {
            let init = cpu.shipped_weights(family).unwrap();
            assert_eq!(init, &BackboneInit::Shipped(format!("cpu_{}", family.name())));
            assert!(init.bytes().unwrap().len() > 1_000_000);
        }
        assert_eq!(lexical(Path::new("a/./b/../../c/../d")), Path::new("d"));
        assert_eq!(lexical(Path::new("../x/..")), Path::new(".."));
    }

    #[test]
    fn a_bad_number_or_name_in_a_preset_is_named_at_load_time() {
        let dir = std::env::temp_dir().join(format!("ablate-preset-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let smoke = include_str!("../presets/smoke.toml");
        // A training preset given as a file beside the preset, with a bad number.
        let cell = presets::text("smoke_resnet").unwrap().replace("rot_aug_rate = 0.6", "rot_aug_rate = 1.5");
        std::fs::write(dir.join("bad_cell.toml"), cell).unwrap();
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, smoke.replacen("resnet = \"smoke_resnet\"", "resnet = \"bad_cell.toml\"", 1)).unwrap();
        let err = Preset::load(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("rot_aug_rate") && err.contains("bad.toml") && err.contains("bad_cell.toml"), "{err}");
        // An unknown training preset name.
        std::fs::write(&bad, smoke.replacen("vit = \"smoke_vit\"", "vit = \"tiny\"", 1)).unwrap();
        let err = Preset::load(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("`tiny`") && err.contains("smoke_vit"), "{err}");
        // The grid's frames have one size: a cell of another crop size is refused.
        std::fs::write(&bad, smoke.replacen("vit = \"smoke_vit\"", "vit = \"micro\"", 1)).unwrap();
        let err = Preset::load(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("crop size") && err.contains("64"), "{err}");
        // The pretraining must train the cells' backbone on 2D keypoints.
        std::fs::write(&bad, smoke.replacen("resnet = \"smoke_resnet_keypoints\"", "resnet = \"smoke_vit_keypoints\"", 1)).unwrap();
        let err = Preset::load(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("resnet pretraining"), "{err}");
        // An instruction set that cannot be pinned.
        std::fs::write(&bad, smoke.replacen("cell_processes", "cpu_isa = \"avx9\"\ncell_processes", 1)).unwrap();
        let err = Preset::load(bad.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("cpu_isa: unknown instruction set `avx9` (expected avx2)"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
