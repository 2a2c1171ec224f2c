//! Dataset arguments shared by `hamer train` and `hamer evaluate`: a stored dataset
//! folder (from `hamer synth`) or one of the real-dataset readers, named by a prefix.
//!
//! ```text
//! data/studio                       stored dataset folder (dataset.json + shards)
//! freihand:FreiHAND_pub_v2          FreiHAND root; training split for train, evaluation split for eval
//! freihand-training:ROOT            FreiHAND's training split, whatever the command
//! freihand-evaluation:ROOT          FreiHAND's evaluation split, whatever the command
//! hint:ANNOTATIONS[,IMAGES]         HInt per-image JSON folder (images default to the same folder)
//! coco:ANNOTATION_FILE[,IMAGES]     COCO-WholeBody hands (images default to the file's folder)
//! hamer-tars:ROOT[,MIX.toml]        HaMeR's released shards as its mix_all mixture (training only;
//!                                   ROOT is hamer_training_data/ or its dataset_tars/), or the
//!                                   mixture a TOML file describes
//! hamer-tars:PATTERN[;PATTERN...]   shards of one dataset (brace patterns or folders)
//! ```

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use data::mixture::Mixture;
use data::readers::{coco_wholebody, freihand, hint, Dataset};
use data::sample::Sample;
use data::store;

/// What a dataset is read for: picks FreiHAND's split for a bare `freihand:`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    Train,
    Evaluate,
}

/// A parsed dataset argument.
#[derive(Clone, Debug, PartialEq)]
pub enum DataSpec {
    Stored(PathBuf),
    Freihand {
        root: PathBuf,
        split: Option<freihand::Split>,
    },
    Hint {
        annotations: PathBuf,
        images: PathBuf,
    },
    Coco {
        annotation_file: PathBuf,
        images: PathBuf,
    },
    /// HaMeR's shards, streamed (training only): a release root with an optional mixture
    /// file, or shard patterns.
    HamerTars {
        spec: String,
    },
}

/// `A[,B]` → (A, B or `default(A)`).
fn pair(rest: &str, default: impl FnOnce(&Path) -> PathBuf) -> (PathBuf, PathBuf) {
    match rest.split_once(',') {
        Some((a, b)) => (PathBuf::from(a), PathBuf::from(b)),
        None => {
            let a = PathBuf::from(rest);
            let b = default(&a);
            (a, b)
        }
    }
}

impl DataSpec {
    /// Parses one argument (see the module docs).
    pub fn parse(arg: &str) -> anyhow::Result<Self> {
        let Some((prefix, rest)) = arg.split_once(':') else {
            return Ok(DataSpec::Stored(PathBuf::from(arg)));
        };
        if rest.is_empty() {
            bail!("dataset `{arg}`: no path after `{prefix}:`");
        }
        Ok(match prefix {
            "freihand" => DataSpec::Freihand { root: rest.into(), split: None },
            "freihand-training" => DataSpec::Freihand { root: rest.into(), split: Some(freihand::Split::Training) },
            "freihand-evaluation" => DataSpec::Freihand { root: rest.into(), split: Some(freihand::Split::Evaluation) },
            "hint" => {
                let (annotations, images) = pair(rest, Path::to_path_buf);
                DataSpec::Hint { annotations, images }
            }
            "hamer-tars" => DataSpec::HamerTars { spec: rest.to_string() },
            "coco" => {
                let (annotation_file, images) =
                    pair(rest, |f| f.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf));
                DataSpec::Coco { annotation_file, images }
            }
            // A path that merely contains a colon (`./a:b`) is a stored dataset.
            _ if Path::new(arg).exists() => DataSpec::Stored(PathBuf::from(arg)),
            other => bail!(
                "dataset `{arg}`: unknown reader `{other}:` (expected a dataset folder, freihand:, freihand-training:, freihand-evaluation:, hint:, coco: or hamer-tars:)"
            ),
        })
    }

    /// Reads every sample. `skip_missing` is passed to the readers (missing images
    /// are skipped and counted instead of failing); stored datasets ignore it.
    pub fn load(
        &self,
        purpose: Purpose,
        skip_missing: bool,
        hands_mean: &[f64],
    ) -> anyhow::Result<Vec<Sample>> {
        let read = |dataset: Dataset, what: &str| -> anyhow::Result<Vec<Sample>> {
            if !dataset.skipped.is_empty() {
                eprintln!(
                    "{what}: skipped {} entries whose image is missing",
                    dataset.skipped.len()
                );
            }
            if !dataset.dropped.is_empty() {
                eprintln!(
                    "{what}: dropped {} hands without a usable box",
                    dataset.dropped.len()
                );
            }
            dataset
                .load_all()
                .with_context(|| format!("reading the images of {what}"))
        };
        let samples = match self {
            DataSpec::HamerTars { .. } => bail!(
                "dataset {}: HaMeR's shards are streamed for training (hamer train --data hamer-tars:...); evaluate on HaMeR's evaluation files with hamer-npz:FILE,IMAGES",
                self.name()
            ),
            DataSpec::Stored(dir) => {
                let index = store::open(dir)
                    .with_context(|| format!("opening dataset {}", dir.display()))?;
                store::read_all(dir, &index)
                    .with_context(|| format!("reading dataset {}", dir.display()))?
            }
            DataSpec::Freihand { root, split } => {
                let split = split.unwrap_or(match purpose {
                    Purpose::Train => freihand::Split::Training,
                    Purpose::Evaluate => freihand::Split::Evaluation,
                });
                let mut opts = freihand::FreihandOptions::new(root, split);
                opts.skip_missing = skip_missing;
                // FreiHAND stores finger rotations relative to the mean hand; adding the
                // training hand model's mean makes them absolute, as the trainer expects.
                opts.hands_mean =
                    (hands_mean.len() == 45).then(|| std::array::from_fn(|k| hands_mean[k] as f32));
                let what = format!("FreiHAND {} split in {}", split.prefix(), root.display());
                read(
                    freihand::read(&opts).with_context(|| format!("reading {what}"))?,
                    &what,
                )?
            }
            DataSpec::Hint {
                annotations,
                images,
            } => {
                let mut opts = hint::HintOptions::new(annotations, images, "hint");
                opts.skip_missing = skip_missing;
                let what = format!("HInt annotations in {}", annotations.display());
                read(
                    hint::read(&opts).with_context(|| format!("reading {what}"))?,
                    &what,
                )?
            }
            DataSpec::Coco {
                annotation_file,
                images,
            } => {
                let mut opts = coco_wholebody::CocoWholeBodyOptions::new(annotation_file, images);
                opts.skip_missing = skip_missing;
                let what = format!("COCO-WholeBody annotations {}", annotation_file.display());
                read(
                    coco_wholebody::read(&opts).with_context(|| format!("reading {what}"))?,
                    &what,
                )?
            }
        };
        if samples.is_empty() {
            bail!("dataset {}: no samples", self.name());
        }
        Ok(samples)
    }

    /// A short name for reports: the folder's (or file's) name with the reader prefix.
    pub fn name(&self) -> String {
        let base = |p: &Path| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        };
        match self {
            DataSpec::Stored(dir) => base(dir),
            DataSpec::Freihand { root, split: None } => format!("freihand:{}", base(root)),
            DataSpec::Freihand {
                root,
                split: Some(s),
            } => format!("freihand-{}:{}", s.prefix(), base(root)),
            DataSpec::Hint { annotations, .. } => format!("hint:{}", base(annotations)),
            DataSpec::Coco {
                annotation_file, ..
            } => format!("coco:{}", base(annotation_file)),
            DataSpec::HamerTars { spec } => format!("hamer-tars:{spec}"),
        }
    }

    /// The mixture of a `hamer-tars:` argument with `fraction` of each dataset's samples
    /// (`None` for the other readers): `ROOT` (a folder holding `dataset_tars/` or the
    /// dataset folders themselves) is HaMeR's `mix_all`, `ROOT,MIX.toml` the mixture the
    /// file describes over ROOT, anything else shard patterns of one dataset.
    pub fn mixture(&self, fraction: f64) -> anyhow::Result<Option<Mixture>> {
        let DataSpec::HamerTars { spec } = self else {
            return Ok(None);
        };
        let mut m = match Mixture::from_release_arg(spec)? {
            Some(m) => m,
            None => Mixture::single("hamer-tars", spec)?,
        };
        m.fraction = fraction;
        m.validate().map_err(|e| anyhow::anyhow!("dataset hamer-tars:{spec}: {e}"))?;
        Ok(Some(m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arguments_parse_into_readers() {
        let check =
            |arg: &str, want: DataSpec| assert_eq!(DataSpec::parse(arg).unwrap(), want, "{arg}");
        check("data/studio", DataSpec::Stored("data/studio".into()));
        check(
            "freihand:/d/fh",
            DataSpec::Freihand {
                root: "/d/fh".into(),
                split: None,
            },
        );
        check(
            "freihand-evaluation:/d/fh",
            DataSpec::Freihand {
                root: "/d/fh".into(),
                split: Some(freihand::Split::Evaluation),
            },
        );
        check(
            "hint:/h/ann",
            DataSpec::Hint {
                annotations: "/h/ann".into(),
                images: "/h/ann".into(),
            },
        );
        check(
            "hint:/h/ann,/h/img",
            DataSpec::Hint {
                annotations: "/h/ann".into(),
                images: "/h/img".into(),
            },
        );
        check(
            "coco:/c/a.json",
            DataSpec::Coco {
                annotation_file: "/c/a.json".into(),
                images: "/c".into(),
            },
        );
        check("hamer-tars:/d/hamer_training_data", DataSpec::HamerTars { spec: "/d/hamer_training_data".into() });
        for bad in ["mpii:/x", "coco:"] {
            assert!(DataSpec::parse(bad).is_err(), "{bad}");
        }
    }
}
